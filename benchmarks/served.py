"""A real `jpal serve` for the benchmarks that measure one (answer_latency, load, join_load,
robot_latency): a free port on 127.0.0.1, the server's environment, the start that waits until every
worker has answered /health, and the stop."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import httpx


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def server_environment(
    data_dir: str, port: int, database_url: str | None = None, app_dir: str | None = None
) -> dict[str, str]:
    """This environment with the server's data directory and base URL; its database is the data
    directory's SQLite file unless ``database_url`` names another, and ``app_dir`` serves another
    checkout's ``app`` package."""
    env = {**os.environ, "JPAL_DATA_DIR": data_dir, "JPAL_BASE_URL": f"http://127.0.0.1:{port}"}
    env.pop("JPAL_DATABASE_URL", None)
    if database_url:
        env["JPAL_DATABASE_URL"] = database_url
    if app_dir:
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [app_dir, env.get("PYTHONPATH")]))
    return env


def start_server(env: dict[str, str], port: int, workers: int = 1) -> subprocess.Popen[bytes]:
    """`jpal serve --workers N` on 127.0.0.1:port; returns once all N workers answer /health."""
    command = [sys.executable, "-m", "app.cli", "serve", "--host", "127.0.0.1", "--port", str(port)]
    command += ["--workers", str(workers)]
    server = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    seen: set[str] = set()
    for _ in range(600):  # at most 60 s
        try:
            response = httpx.get(f"http://127.0.0.1:{port}/health", timeout=1.0)  # a new connection each time
            if response.status_code == 200:
                seen.add(response.headers.get("x-jpal-worker", ""))
                if len(seen) >= workers:
                    return server
        except httpx.HTTPError:
            pass
        if server.poll() is not None:
            raise SystemExit(f"jpal serve exited with code {server.returncode}")
        time.sleep(0.1)
    server.terminate()
    raise SystemExit("jpal serve did not answer /health within 60 s")


def stop_server(server: subprocess.Popen[bytes]) -> None:
    server.terminate()
    server.wait(timeout=10)


@dataclass(frozen=True)
class Served:
    base_url: str
    env: dict[str, str]  # the server's, for `jpal` commands on its database
    pid: int  # the server's main process (its CPU time: /proc/PID/stat)

    def jpal(self, *args: str) -> str:
        """The output of ``jpal ARGS`` on the server's database."""
        command = [sys.executable, "-m", "app.cli", *args]
        return subprocess.run(command, env=self.env, capture_output=True, text=True, check=True).stdout


@contextmanager
def serving(
    data_dir: str, workers: int = 1, database_url: str | None = None, app_dir: str | None = None
) -> Iterator[Served]:
    """A healthy `jpal serve` on ``data_dir`` (its SQLite file, or ``database_url``), stopped on exit."""
    port = free_port()
    env = server_environment(data_dir, port, database_url, app_dir)
    server = start_server(env, port, workers)
    try:
        yield Served(f"http://127.0.0.1:{port}", env, server.pid)
    finally:
        stop_server(server)
