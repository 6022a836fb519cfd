"""The built image serves: its container becomes healthy (the image's own HEALTHCHECK) and `jpal
bot` plays a session against it, once on the image's default SQLite file in /data and once as
compose.yaml's app (its command and environment) on a PostgreSQL container.

Needs a Docker engine with the image in it: `scripts/with-docker.sh` starts an engine and
`scripts/build-image.sh` builds the image (JPAL_IMAGE, default jpal-ha-lab:local) and its base;
the PostgreSQL image is built here on that base (tests/e2e/postgres/). `.ci/run` does all of it
(scripts/image-check.sh) with JPAL_REQUIRE_DOCKER=1, so that there a missing engine fails instead
of skipping. Containers use the host's network (the engine's default bridge is off) on free
127.0.0.1 ports.
"""

from __future__ import annotations

import json
import os
import re
import socket
import subprocess
import sys
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import yaml

PROJECT_ROOT = Path(__file__).resolve().parents[2]
DOCKER = os.environ.get("DOCKER", "docker")
IMAGE = os.environ.get("JPAL_IMAGE", "jpal-ha-lab:local")
BASE = os.environ.get("JPAL_BASE_IMAGE", "jpal-base:bookworm")
POSTGRES_IMAGE = "jpal-test-postgres:15"


def _docker(*args: str, timeout: float = 120, check: bool = True) -> str:
    done = subprocess.run([DOCKER, *args], capture_output=True, text=True, timeout=timeout)
    if check:
        assert done.returncode == 0, f"docker {' '.join(args)}: {done.stderr}"
    return done.stdout.strip()


def _engine_answers() -> bool:
    try:
        return subprocess.run([DOCKER, "version"], capture_output=True, timeout=30).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


@pytest.fixture(scope="module")
def image() -> str:
    if not _engine_answers():
        reason = f"no Docker engine answers ({DOCKER} version failed; scripts/with-docker.sh starts one)"
        if os.environ.get("JPAL_REQUIRE_DOCKER"):
            pytest.fail(reason)
        pytest.skip(reason)
    if not _docker("image", "ls", "--quiet", IMAGE):
        pytest.fail(f"the engine has no {IMAGE}: scripts/build-image.sh {IMAGE}")
    return IMAGE


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Container:
    """A container of the test's, removed (with its anonymous volumes) when the test ends."""

    def __init__(self, image: str, *args: str, env: dict[str, str], command: list[str] | None = None) -> None:
        self.name = f"jpal-test-{uuid.uuid4().hex[:12]}"
        options = [f"--env={key}={value}" for key, value in env.items()]
        _docker("run", "--detach", "--name", self.name, "--network", "host", *options, *args, image, *(command or []))

    def health(self) -> str:
        return _docker("inspect", "--format", "{{if .State.Health}}{{.State.Health.Status}}{{end}}", self.name)

    def running(self) -> bool:
        return _docker("inspect", "--format", "{{.State.Running}}", self.name) == "true"

    def logs(self) -> str:
        done = subprocess.run([DOCKER, "logs", self.name], capture_output=True, text=True, timeout=60)
        return (done.stdout + done.stderr)[-3000:]

    def exec(self, *args: str) -> str:
        return _docker("exec", self.name, *args)

    def wait_healthy(self, seconds: float = 180) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            if not self.running():
                raise AssertionError(f"{self.name} exited: {self.logs()}")
            if self.health() == "healthy":
                return
            time.sleep(1)
        raise AssertionError(f"{self.name} not healthy after {seconds} s ({self.health()}): {self.logs()}")

    def remove(self) -> None:
        _docker("rm", "--force", "--volumes", self.name, check=False)


@pytest.fixture
def containers() -> Iterator[list[Container]]:
    started: list[Container] = []
    yield started
    for container in started:
        container.remove()


def _play_one_session(app: Container, base_url: str) -> dict[str, object]:
    link = app.exec("jpal", "link", "--algorithm", "jpal", "--seed", "3").strip()
    assert link.startswith(f"{base_url}/s/"), link
    page = httpx.get(link, timeout=30)
    assert page.status_code == 200 and "participant.js" in page.text
    played = subprocess.run(
        [sys.executable, "-m", "app.cli", "bot", link, "--seed", "1"],
        env={key: value for key, value in os.environ.items() if not key.startswith("JPAL_")},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert played.returncode == 0, played.stderr
    summary = dict(json.loads(played.stdout))
    assert summary["status"] == "finished" and int(summary["answers"]) > 0, summary
    token = link.rsplit("/", 1)[-1]
    assert httpx.get(f"{base_url}/api/sessions/{token}", timeout=30).json()["status"] == "finished"
    return summary


def test_the_image_runs_as_a_non_root_user_without_test_tools_or_pip(image: str) -> None:
    absent = ("pytest", "pip", "playwright", "ruff", "hypothesis")
    probe = (
        "import importlib.util, os; "
        # what the app imports, after the build removed the packages' test suites and torch's headers
        "import torch, scipy.stats, pandas, matplotlib, scikit_posthocs, app.web.app; "
        f"print(os.getuid(), *[name for name in {absent!r} if importlib.util.find_spec(name)])"
    )
    printed = _docker("run", "--rm", "--network", "none", "--entrypoint", "python3", image, "-c", probe).split()
    assert printed == ["10001"]


def test_the_image_serves_a_session_on_its_sqlite_file(image: str, containers: list[Container]) -> None:
    port = _free_port()
    base_url = f"http://127.0.0.1:{port}"
    env = {"JPAL_BASE_URL": base_url, "JPAL_HEALTH_URL": f"{base_url}/health"}
    app = Container(
        image, "--health-interval=2s", env=env, command=["serve", "--host", "127.0.0.1", "--port", str(port)]
    )
    containers.append(app)
    app.wait_healthy()
    assert httpx.get(f"{base_url}/health", timeout=10).json()["status"] == "ok"
    _play_one_session(app, base_url)
    assert "jpal.sqlite3" in app.exec("ls", "/data")


def _compose_value(value: str, overrides: dict[str, str]) -> str:
    """``${NAME:-default}`` as compose substitutes it, NAME taken from ``overrides``."""
    return re.sub(r"\$\{(\w+):-([^}]*)\}", lambda m: overrides.get(m.group(1), m.group(2)), value)


def _postgres_image() -> str:
    if not _docker("image", "ls", "--quiet", POSTGRES_IMAGE):
        context = str(PROJECT_ROOT / "tests" / "e2e" / "postgres")
        build = ["build", "--network", "host", "--build-arg", f"BASE={BASE}", "--tag", POSTGRES_IMAGE, context]
        _docker(*build, timeout=900)
    return POSTGRES_IMAGE


def test_compose_files_app_serves_a_session_on_a_postgresql_container(image: str, containers: list[Container]) -> None:
    compose = yaml.safe_load((PROJECT_ROOT / "compose.yaml").read_text(encoding="utf-8"))
    db, app_service = compose["services"]["db"], compose["services"]["app"]
    db_port, port = _free_port(), _free_port()
    base_url = f"http://127.0.0.1:{port}"
    overrides = {"JPAL_DB_PASSWORD": "image-test-secret", "JPAL_BASE_URL": base_url}

    db_env = {key: _compose_value(value, overrides) for key, value in db["environment"].items()}
    postgres = Container(_postgres_image(), env={**db_env, "PGPORT": str(db_port)})
    containers.append(postgres)
    ready = " ".join(db["healthcheck"]["test"][1:])  # CMD-SHELL's command
    deadline = time.monotonic() + 60
    while subprocess.run([DOCKER, "exec", postgres.name, "sh", "-c", ready], capture_output=True).returncode != 0:
        assert postgres.running() and time.monotonic() < deadline, postgres.logs()
        time.sleep(0.5)

    env = {key: _compose_value(value, overrides) for key, value in app_service["environment"].items()}
    env["JPAL_DATABASE_URL"] = env["JPAL_DATABASE_URL"].replace("@db:5432/", f"@127.0.0.1:{db_port}/")
    env["JPAL_HEALTH_URL"] = f"{base_url}/health"
    command = [_compose_value(part, overrides) for part in app_service["command"]]
    host_at, port_at = command.index("--host") + 1, command.index("--port") + 1
    command[host_at], command[port_at] = "127.0.0.1", str(port)  # the host's network: a free port
    app = Container(image, "--health-interval=2s", env=env, command=command)
    containers.append(app)
    app.wait_healthy()
    _play_one_session(app, base_url)
    workers = int(command[command.index("--workers") + 1])
    assert _workers_answering(base_url, workers) == workers  # compose's --workers, each one serving
    finished = postgres.exec(
        "psql",
        "-U",
        db_env["POSTGRES_USER"],
        "-d",
        db_env["POSTGRES_DB"],
        "-Atc",
        "select count(*) from participant_sessions where status = 'finished'",
    )
    assert finished == "1"  # the session is in the PostgreSQL container's database


def _workers_answering(base_url: str, expected: int, seconds: float = 30) -> int:
    """How many server processes answer /health (X-Jpal-Worker, each request on a new connection),
    asking until ``expected`` did or ``seconds`` passed."""
    seen: set[str] = set()
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline and len(seen) < expected:
        seen.add(httpx.get(f"{base_url}/health", timeout=10).headers["x-jpal-worker"])
    return len(seen)
