"""`jpal bot` plays sessions of every algorithm through the HTTP API of a real `jpal serve`."""

from __future__ import annotations

import json

import httpx
import pytest


@pytest.mark.parametrize("algorithm", ["parenting", "jpal", "jpal-ha"])
def test_jpal_bot_finishes_a_session(server, algorithm):
    url = server.jpal("link", "--algorithm", algorithm, "--study", "bots").strip()
    assert url.startswith(f"{server.base_url}/s/")
    summary = json.loads(server.jpal("bot", url, "--mistakes", "0.1", "--seed", "1"))
    assert summary["status"] == "finished" and summary["completion_code"]
    assert summary["counters"]["optimal_found"] is True and summary["refused"] > 0
    token = url.rsplit("/", 1)[-1]
    assert httpx.get(f"{server.base_url}/api/sessions/{token}", timeout=60).json()["status"] == "finished"


def test_bot_refuses_a_url_that_is_not_a_participant_link(server):
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "bot", f"{server.base_url}/nothing"],
        env=server.env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode != 0 and "not a participant link" in done.stderr and "Traceback" not in done.stderr
