"""Finding 3 of issue 14 against a real `jpal serve`: X-Forwarded-For is trusted only from the
proxies named by --forwarded-allow-ips (default none, not even loopback, unlike uvicorn's own
default). Otherwise every login attempt through a local proxy could claim a new address and
escape the per (name, address) limit."""

from __future__ import annotations

import re
import subprocess
import sys

import httpx

from tests.e2e.conftest import start_server

PASSWORD = "correct horse battery"


def failed_logins_with_new_addresses(base_url: str, attempts: int) -> list[int]:
    statuses = []
    with httpx.Client(base_url=base_url, timeout=30) as client:
        for number in range(attempts):
            match = re.search(r'name="csrf_token" value="([^"]+)"', client.get("/login").text)
            assert match
            form = {"csrf_token": match.group(1), "username": "alice", "password": "wrong password"}
            headers = {"X-Forwarded-For": f"203.0.113.{number + 1}"}
            statuses.append(client.post("/login", data=form, headers=headers).status_code)
    return statuses


def create_alice(server) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "admin", "create-user", "alice", "--password-stdin"],
        input=PASSWORD + "\n",
        env=server.env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr


def test_forwarded_addresses_are_ignored_unless_the_proxy_is_named(tmp_path, data_dir_database):
    server = start_server(tmp_path, data_dir_database)
    try:
        create_alice(server)
        statuses = failed_logins_with_new_addresses(server.base_url, 6)
    finally:
        server.process.terminate()
        server.process.wait(timeout=10)
    assert statuses == [401] * 5 + [429]  # one pair: the claimed addresses do not count

    trusting = start_server(tmp_path, data_dir_database, extra_args=("--forwarded-allow-ips", "127.0.0.1"))
    try:
        statuses = failed_logins_with_new_addresses(trusting.base_url, 6)
    finally:
        trusting.process.terminate()
        trusting.process.wait(timeout=10)
    assert statuses == [401] * 6  # the named proxy's X-Forwarded-For is each client's address
