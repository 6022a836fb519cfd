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

from app.services.simulation.bot import play
from tests.databases import jpal_env
from tests.e2e.conftest import _free_port

PASSWORD = "a password nobody logs 7"
METRICS_TOKEN = "metrics-token-that-stays-secret"
ACCESS_FIELDS = {"time", "level", "request_id", "worker", "method", "route", "status", "latency_ms"}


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
    answers = [line for line in access if line["route"] == "/api/sessions/{token}/answers"]
    assert len(answers) == played.answers + played.refused
    assert all(set(line) >= ACCESS_FIELDS and line["method"] == "POST" for line in answers)
    assert len({line["request_id"] for line in access}) == len(access)
    assert {"GET", "POST"} <= {line["method"] for line in access}
    events = [line["event"] for line in lines if line["logger"] == "jpal.events"]
    assert events[0] == "session_started" and events[-1] == "session_finished"


def test_a_demo_server_logs_json_records_only_and_no_secret_at_debug_level(tmp_path: Path, data_dir_database: str):
    """`jpal serve --demo --log-format json --log-level debug` with a robot connected: the log
    stream (stderr) is JSON records only, the banner among them; the demo's links and password
    are on stdout (the terminal) only; no token, password, robot key or cookie in any record;
    a well-formed X-Request-ID is kept, a malformed one replaced."""
    from tests.e2e.fake_robot import FakeRobot, channel_url

    port = _free_port()
    base_url = f"http://127.0.0.1:{port}"
    env = jpal_env(tmp_path, data_dir_database, JPAL_BASE_URL=base_url)
    jpal = [sys.executable, "-m", "app.cli"]
    out_path, err_path = tmp_path / "stdout.txt", tmp_path / "stderr.jsonl"
    with out_path.open("wb") as out, err_path.open("wb") as err:
        process = subprocess.Popen(
            [*jpal, "serve", "--port", str(port), "--demo", "--log-format", "json", "--log-level", "debug"],
            env=env,
            stdout=out,
            stderr=err,
        )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{base_url}/health", timeout=1).status_code == 200:
                    break
            except httpx.HTTPError:
                time.sleep(0.2)
        link, key = (
            subprocess.run(
                [*jpal, "link", "--study", "robots", "--robot"],
                env=env,
                capture_output=True,
                text=True,
                check=True,
                timeout=120,
            )
            .stdout.strip()
            .split("\n")
        )
        robot = FakeRobot(channel_url(base_url), key.split()[-1]).start()
        try:
            played = play(link, seed=2, max_answers=6)
        finally:
            robot.stop()
        assert played.answers > 0 and robot.welcome is not None
        kept = httpx.get(f"{base_url}/health", headers={"X-Request-ID": "lb-42.abc_DEF"}, timeout=30)
        assert kept.headers["x-request-id"] == "lb-42.abc_DEF"
        replaced = httpx.get(f"{base_url}/health", headers={"X-Request-ID": "x" * 65}, timeout=30)
        assert re.fullmatch(r"[0-9a-f]{16}", replaced.headers["x-request-id"])
        time.sleep(0.5)
    finally:
        process.terminate()
        process.wait(timeout=30)

    terminal = out_path.read_text()
    password = re.search(r"password (\S+)", terminal)
    tokens = re.findall(r"/(?:s|join)/([A-Za-z0-9_-]{16,})", terminal)
    assert password is not None and len(tokens) >= 4, terminal
    secrets = [password[1], *tokens, link.rsplit("/", 1)[1], key.split()[-1]]
    text = err_path.read_text()
    for secret in secrets:
        assert secret not in text
        assert secret[-12:] not in text  # nor a part of it (a frame's preview showed 25 of 32 characters)
    records = _lines(err_path)  # every line of the stream is a JSON record
    assert {"serving", "front_page"} <= {r.get("event") for r in records if r["logger"] == "jpal.serve"}
    access = [r for r in records if r["logger"] == "jpal.access"]
    assert all(set(r) >= ACCESS_FIELDS for r in access)
    assert "lb-42.abc_DEF" in {r["request_id"] for r in access}
    assert "x" * 65 not in text
