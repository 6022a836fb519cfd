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
from collections import Counter

import httpx
import pytest
from sqlalchemy import create_engine, select
from sqlalchemy.orm import Session

from app.db.engine import make_session_factory
from app.db.models import ParticipantSession, SessionAnswer, Study
from app.services.participant import SessionManager, hash_token
from app.services.simulation.bot import play

PASSWORD = "shutdown test password 1"
STOPPED_WITHIN_SECONDS = 15  # the monitor stream ends at once (app.web.draining); the rest is slack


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


IN_FLIGHT = 20


@pytest.mark.parametrize("server", [2], indirect=True)
def test_sigterm_under_two_workers_with_twenty_answers_in_flight_replies_no_5xx(server) -> None:
    """20 participants answering at once on `jpal serve --workers 2`, SIGTERM to the master: every
    answer the server replied to got a 2xx or 4xx (none lost to a cancelled training after its
    commit, which was a 500 under the 3-second grace), and every acknowledged answer is stored."""
    factory_engine = create_engine(server.database_url)
    manager = SessionManager(make_session_factory(factory_engine))
    links = [
        f"{server.base_url}/s/{manager.create_session(study_name='shutdown2', algorithm='jpal-ha', seed=100 + i)[0]}"
        for i in range(IN_FLIGHT)
    ]
    factory_engine.dispose()
    codes: Counter[int] = Counter()
    acked: dict[str, int] = {}
    lock = threading.Lock()
    all_answering = threading.Barrier(IN_FLIGHT + 1)

    def player(link: str) -> None:
        token = link.rsplit("/", 1)[1]
        answered = 0

        def on_response(response: httpx.Response) -> None:
            nonlocal answered
            if response.request.method != "POST" or not response.request.url.path.endswith("/answers"):
                return
            with lock:
                codes[response.status_code] += 1
            if response.status_code == 200:
                response.read()
                if response.json()["accepted"]:
                    acked[token] = max(acked.get(token, 0), int(json.loads(response.request.content)["seq"]) + 1)
                    answered += 1
                    if answered == 2:
                        with contextlib.suppress(threading.BrokenBarrierError):
                            all_answering.wait(120)

        client = httpx.Client(base_url=server.base_url, timeout=120, event_hooks={"response": [on_response]})
        with contextlib.suppress(Exception):  # the server stops mid-session, as intended
            play(link, seed=1, client=client)

    threads = [threading.Thread(target=player, args=(link,), daemon=True) for link in links]
    for thread in threads:
        thread.start()
    all_answering.wait(300)  # every participant has two answers stored: the next ones are in flight
    signalled = time.monotonic()
    server.process.send_signal(signal.SIGTERM)
    server.process.wait(timeout=120)
    stopped_after = time.monotonic() - signalled
    for thread in threads:
        thread.join(60)
    print(f"answer replies by status: {dict(sorted(codes.items()))}; stopped after {stopped_after:.1f} s")
    assert not [code for code in codes if code >= 500], codes

    by_hash = {hash_token(link.rsplit("/", 1)[1]): link.rsplit("/", 1)[1] for link in links}
    engine = create_engine(server.database_url)
    with Session(engine) as db:
        for session in db.scalars(select(ParticipantSession)).all():
            stored = db.scalars(select(SessionAnswer.query_index).where(SessionAnswer.session_id == session.id)).all()
            assert sorted(stored) == list(range(session.answers_count))  # no hole, no half-stored answer
            done = acked.get(by_hash[session.token_hash], 0)
            assert done <= session.answers_count <= done + 1  # at most the one whose reply never left
    engine.dispose()
