"""`jpal serve --log-format json --log-level debug` on a real server: one access line per request
with the route's template, the app's events, /metrics for the experimenter and the metrics token
only, and no token, password or cookie in any log line."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from app.services.bot import play
from tests.databases import jpal_env
from tests.e2e.conftest import _free_port

PASSWORD = "a password nobody logs 7"
METRICS_TOKEN = "metrics-token-that-stays-secret"
ACCESS_FIELDS = {"method", "path", "status", "duration_ms", "worker", "request_id"}


@pytest.fixture
def logged_server(tmp_path: Path, data_dir_database: str):
    port = _free_port()
    base_url = f"http://127.0.0.1:{port}"
    env = jpal_env(tmp_path, data_dir_database, JPAL_BASE_URL=base_url, JPAL_METRICS_TOKEN=METRICS_TOKEN)
    jpal = [sys.executable, "-m", "app.cli"]
    created = subprocess.run(
        [*jpal, "admin", "create-user", "lab", "--password-stdin"],
        input=PASSWORD + "\n",
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert created.returncode == 0, created.stderr
    log_path = tmp_path / "server.jsonl"
    with log_path.open("wb") as log:
        process = subprocess.Popen(
            [*jpal, "serve", "--port", str(port), "--log-format", "json", "--log-level", "debug"],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=log,
        )
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{base_url}/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.2)
        token = subprocess.run(
            [*jpal, "link", "--seed", "5"], env=env, capture_output=True, text=True, check=True, timeout=120
        ).stdout.strip()
        yield base_url, token, log_path
    finally:
        process.terminate()
        process.wait(timeout=30)


def _lines(path: Path) -> list[dict[str, object]]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def test_access_lines_events_and_metrics_without_secrets(logged_server) -> None:
    base_url, link, log_path = logged_server
    token = link.rsplit("/", 1)[1]
    played = play(link, seed=2)
    assert played.state["status"] == "finished"
    assert httpx.get(f"{base_url}/s/{token}x?secret={token}", timeout=30).status_code in (404, 422)

    assert httpx.get(f"{base_url}/metrics", timeout=30).status_code == 401
    wrong = httpx.get(f"{base_url}/metrics", headers={"Authorization": "Bearer nope"}, timeout=30)
    assert wrong.status_code == 401
    with httpx.Client(base_url=base_url, timeout=30) as browser:
        form = browser.get("/login")
        csrf = re.search(r'name="csrf_token" value="([^"]+)"', form.text)
        assert csrf is not None
        login = browser.post("/login", data={"username": "lab", "password": PASSWORD, "csrf_token": csrf[1]})
        assert login.status_code == 303
        cookie = browser.cookies["jpal_session"]
        assert browser.get("/metrics").status_code == 200  # a logged-in experimenter
    scraped = httpx.get(f"{base_url}/metrics", headers={"Authorization": f"Bearer {METRICS_TOKEN}"}, timeout=30)
    assert scraped.status_code == 200 and scraped.headers["content-type"].startswith("text/plain")
    metrics = scraped.text
    assert re.search(rf"^jpal_answers_stored_total {played.answers}\.0$", metrics, re.M), metrics
    assert re.search(rf"^jpal_answer_latency_seconds_count {played.answers}\.0$", metrics, re.M)
    assert re.search(rf"^jpal_training_seconds_count {played.answers}\.0$", metrics, re.M)
    assert re.search(r"^jpal_active_sessions 0\.0$", metrics, re.M)  # it finished
    assert re.search(r'^jpal_http_responses_total\{route="/metrics",status="4xx"\} 2\.0$', metrics, re.M)
    time.sleep(0.5)  # the last access line is written once its response is sent

    lines = _lines(log_path)
    text = log_path.read_text()
    for secret in (token, PASSWORD, cookie, METRICS_TOKEN):
        assert secret not in text
    access = [line for line in lines if line["logger"] == "jpal.access"]
    answers = [line for line in access if line["path"] == "/api/sessions/{token}/answers"]
    assert len(answers) == played.answers + played.refused
    assert all(set(line) >= ACCESS_FIELDS and line["method"] == "POST" for line in answers)
    assert len({line["request_id"] for line in access}) == len(access)
    assert {"GET", "POST"} <= {line["method"] for line in access}
    events = [line["event"] for line in lines if line["logger"] == "jpal.events"]
    assert events[0] == "session_started" and events[-1] == "session_finished"
