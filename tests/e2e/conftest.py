"""End-to-end fixtures: a real `jpal serve` process on 127.0.0.1 (on its test's own database, see
tests/databases.py) and Debian's chromium."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

from tests.databases import jpal_env

CHROMIUM = os.environ.get("JPAL_CHROMIUM", "/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--headless",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
OUTPUT_DIR = Path(os.environ.get("JPAL_TEST_OUTPUT", Path(__file__).resolve().parents[2] / "test-output"))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class Server:
    base_url: str
    data_dir: Path
    database_url: str
    env: dict[str, str]
    process: subprocess.Popen[bytes]

    def jpal(self, *args: str) -> str:
        done = subprocess.run(
            [sys.executable, "-m", "app.cli", *args], env=self.env, capture_output=True, text=True, timeout=120
        )
        assert done.returncode == 0, done.stderr
        return done.stdout


STARTUP_S = 180  # each worker imports torch and builds its app: minutes on a shared 2-core machine


def start_server(
    data_dir: Path, database_url: str, port: int | None = None, workers: int = 1, extra_args: tuple[str, ...] = ()
) -> Server:
    """`jpal serve` (with ``workers`` processes) on ``database_url`` (the ``data_dir_database``
    fixture's), healthy once every worker has answered /health."""
    port = port or _free_port()
    env = jpal_env(data_dir, database_url, JPAL_BASE_URL=f"http://127.0.0.1:{port}")
    log = (data_dir / "server.log").open("ab")
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "app.cli",
            "serve",
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--workers",
            str(workers),
            *extra_args,
        ],
        env=env,
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    base_url = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + STARTUP_S
    answered: set[str] = set()  # the workers seen (X-Jpal-Worker); each request a new connection
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"jpal serve exited: {(data_dir / 'server.log').read_text()[-2000:]}")
        try:
            response = httpx.get(f"{base_url}/health", timeout=1)
            if response.status_code == 200:
                answered.add(response.headers["x-jpal-worker"])
                if len(answered) >= workers:
                    return Server(base_url, data_dir, database_url, env, process)
            time.sleep(0.05)
        except httpx.HTTPError:
            time.sleep(0.2)
    process.kill()
    raise RuntimeError(f"jpal serve did not become healthy within {STARTUP_S} s")


@pytest.fixture
def server(tmp_path: Path, data_dir_database: str, request: pytest.FixtureRequest) -> Iterator[Server]:
    """A running `jpal serve`; ``@pytest.mark.parametrize("server", [N], indirect=True)`` gives N workers."""
    running = start_server(tmp_path, data_dir_database, workers=getattr(request, "param", 1))
    yield running
    running.process.terminate()
    running.process.wait(timeout=10)


@pytest.fixture(scope="session")
def browser():
    if not Path(CHROMIUM).exists():
        pytest.fail(f"{CHROMIUM} is missing: apt-get install chromium (see .ci/run)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield launched
        launched.close()


@pytest.fixture
def page(browser):
    context = browser.new_context(viewport={"width": 1280, "height": 720})
    yield context.new_page()
    context.close()


@pytest.fixture(scope="session")
def screenshot_dir() -> Path:
    path = OUTPUT_DIR / "screenshots"
    path.mkdir(parents=True, exist_ok=True)  # each test overwrites its own files only
    return path
