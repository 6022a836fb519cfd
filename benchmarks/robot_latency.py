"""Added latency per answer when a session waits for an instant robot (docs/robot.md).

    .venv/bin/python benchmarks/robot_latency.py [--sessions 2]

Starts a real `jpal serve` (SQLite in a temporary directory) and plays the same JPAL-HA sessions
(same seeds) twice with the participant bot: in a study that does not wait for the robot, and in
one that does, each session with `jpal robot`'s controller attached whose driver does nothing (an
instant robot). Per accepted answer it records the time from sending the answer to holding the
next visible question (the bot polls the state every 20 ms while the robot moves, as the page does
every 200 ms). Prints p50 / p95 of both and of the difference.
"""

from __future__ import annotations

import argparse
import os
import sqlite3
import tempfile
import threading
import time
from typing import Any

import httpx
import numpy as np
from served import Served, serving  # benchmarks/ is on the path: scripts run as files

from app.core.gridworld import GridMap
from app.services.robot.controller import Controller
from app.services.simulation.bot import play


class InstantRobot:
    def start(self, grid: GridMap) -> None:
        pass

    def drive(self, command: dict[str, Any]) -> None:
        pass


class TimingClient(httpx.Client):
    """Records, per answer, the ms from its POST to the first state with a visible question."""

    def __init__(self, *args: Any, samples: list[float], **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.samples, self.started = samples, None

    def post(self, url: str, **kwargs: Any) -> httpx.Response:  # type: ignore[override]
        self.started = time.perf_counter()
        response = super().post(url, **kwargs)
        self._seen(response.json()["state"])
        return response

    def get(self, url: str, **kwargs: Any) -> httpx.Response:  # type: ignore[override]
        response = super().get(url, **kwargs)
        self._seen(response.json())
        return response

    def _seen(self, state: dict[str, Any]) -> None:
        if self.started is not None and not state.get("robot_pending"):
            self.samples.append((time.perf_counter() - self.started) * 1000)
            self.started = None


def play_study(server: Served, data_dir: str, study: str, wait: bool, seeds: list[int]) -> list[float]:
    samples: list[float] = []
    for seed in seeds:
        url, key_line = server.jpal("link", "--study", study, "--robot", "--seed", str(seed)).strip().split("\n")
        with sqlite3.connect(os.path.join(data_dir, "jpal.sqlite3")) as db:
            db.execute("UPDATE studies SET robot_wait = ? WHERE name = ?", (int(wait), study))
        controller = Controller(server.base_url.replace("http", "ws", 1) + "/api/robot", key_line.split(": ")[1],
                                InstantRobot(), log=lambda _line: None)  # fmt: skip
        thread = threading.Thread(target=controller.run, daemon=True)
        thread.start()
        with TimingClient(base_url=server.base_url, timeout=60, samples=samples) as client:
            play(url, client=client)
        thread.join(timeout=30)
    return samples


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=int, default=2, help="sessions per study (seeds 1..N)")
    args = parser.parse_args()
    seeds = list(range(1, args.sessions + 1))
    with tempfile.TemporaryDirectory() as data_dir, serving(data_dir) as server:
        plain = np.array(play_study(server, data_dir, "no-wait", False, seeds))
        waiting = np.array(play_study(server, data_dir, "wait", True, seeds))
    print(f"{'study':>22} {'answers':>8} {'p50 ms':>8} {'p95 ms':>8}")
    for name, values in (("no waiting", plain), ("waits (instant robot)", waiting)):
        p50, p95 = np.percentile(values, [50, 95])
        print(f"{name:>22} {len(values):>8} {p50:>8.1f} {p95:>8.1f}")
    if len(plain) == len(waiting):  # the same seeds: the same answers, paired
        added = np.percentile(waiting - plain, [50, 95])
        print(f"{'added per answer':>22} {len(plain):>8} {added[0]:>8.1f} {added[1]:>8.1f}")


if __name__ == "__main__":
    main()
