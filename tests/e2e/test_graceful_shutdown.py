"""SIGTERM to a real `jpal serve` with a monitor (SSE) stream open and a participant's answer in
flight: the server is gone within a few seconds, every acknowledged answer is stored, and at most
the one in flight besides (committed, its reply lost) - the session stays consistent."""

from __future__ import annotations

import contextlib
import json
import re
import signal
import subprocess
import sys
import threading
import time

import httpx
from sqlalchemy import create_engine, select
from sqlalchemy.orm import Session

from app.db.models import ParticipantSession, SessionAnswer, Study
from app.services.bot import play

PASSWORD = "shutdown test password 1"
STOPPED_WITHIN_SECONDS = 15  # uvicorn's graceful timeout is 3 s; the rest is a loaded machine's slack


def _logged_in_client(server) -> httpx.Client:
    created = subprocess.run(
        [sys.executable, "-m", "app.cli", "admin", "create-user", "lab", "--password-stdin"],
        input=PASSWORD + "\n",
        env=server.env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert created.returncode == 0, created.stderr
    client = httpx.Client(base_url=server.base_url, timeout=60)
    csrf = re.search(r'name="csrf_token" value="([^"]+)"', client.get("/login").text)
    assert csrf is not None
    assert (
        client.post("/login", data={"username": "lab", "password": PASSWORD, "csrf_token": csrf[1]}).status_code == 303
    )
    return client


def test_sigterm_with_a_stream_open_and_an_answer_in_flight(server) -> None:
    link = server.jpal("link", "--study", "shutdown", "--algorithm", "jpal-ha", "--seed", "4").strip()
    engine = create_engine(server.database_url)
    with engine.connect() as db:
        study_id = db.scalar(select(Study.id).where(Study.name == "shutdown"))
    dashboard = _logged_in_client(server)
    stream_open = threading.Event()

    def watch() -> None:
        try:
            with dashboard.stream("GET", f"/dashboard/api/studies/{study_id}/monitor/stream") as stream:
                for _chunk in stream.iter_text():
                    stream_open.set()
        except httpx.HTTPError:
            pass  # the server went away: what this test does to it

    acked: list[int] = []
    in_flight = threading.Event()

    def on_request(request: httpx.Request) -> None:
        if request.method == "POST" and len(acked) >= 3:
            in_flight.set()

    def on_response(response: httpx.Response) -> None:
        if response.request.method == "POST" and response.status_code == 200:
            response.read()
            if response.json()["accepted"]:  # answer seq is the session's (seq + 1)-th stored answer
                acked.append(int(json.loads(response.request.content)["seq"]) + 1)

    participant = httpx.Client(
        base_url=server.base_url, timeout=60, event_hooks={"request": [on_request], "response": [on_response]}
    )
    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    assert stream_open.wait(60)

    def answer() -> None:
        with contextlib.suppress(Exception):  # the server stopped mid-session, as intended
            play(link, seed=1, client=participant)

    player = threading.Thread(target=answer, daemon=True)
    player.start()
    assert in_flight.wait(120)
    signalled = time.monotonic()
    server.process.send_signal(signal.SIGTERM)
    server.process.wait(timeout=60)
    stopped_after = time.monotonic() - signalled
    player.join(30)
    watcher.join(30)
    assert stopped_after < STOPPED_WITHIN_SECONDS, stopped_after

    with Session(engine) as db:
        session = db.scalars(select(ParticipantSession)).one()
        stored = db.scalars(select(SessionAnswer.query_index).where(SessionAnswer.session_id == session.id)).all()
    engine.dispose()
    assert sorted(stored) == list(range(session.answers_count))  # no hole, no half-stored answer
    assert acked and max(acked) <= session.answers_count <= max(acked) + 1
