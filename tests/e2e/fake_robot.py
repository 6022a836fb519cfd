"""A fake robot controller for the tests: speaks the robot channel's protocol (docs/robot.md)
over a real WebSocket, in a thread, acknowledging each command after ``delay_s``."""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect


def channel_url(base_url: str) -> str:
    return base_url.replace("http", "ws", 1) + "/api/robot"


@dataclass
class FakeRobot:
    url: str
    key: str
    delay_s: float = 0.0
    done: int = 0  # the last command finished (said in hello)
    silent: bool = False  # receives commands, never acknowledges them
    stop_after: int | None = None  # hang up after acknowledging this command
    received: list[dict[str, Any]] = field(default_factory=list)
    acked: list[tuple[int, float]] = field(default_factory=list)  # (seq, time.time() when sent)
    welcome: dict[str, Any] | None = None
    error: dict[str, Any] | None = None
    _stop: threading.Event = field(default_factory=threading.Event)
    _thread: threading.Thread | None = None

    def start(self) -> FakeRobot:
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)

    def wait_for(self, predicate: Any, timeout: float = 60.0) -> None:
        deadline = time.monotonic() + timeout
        while not predicate(self):
            assert time.monotonic() < deadline, f"timed out; received {len(self.received)}, acked {len(self.acked)}"
            time.sleep(0.02)

    def _run(self) -> None:
        with connect(self.url) as ws:
            ws.send(json.dumps({"type": "hello", "key": self.key, "done": self.done}))
            first = json.loads(ws.recv(timeout=10))
            if first["type"] != "welcome":
                self.error = first
                return
            self.welcome = first
            while not self._stop.is_set():
                try:
                    message = json.loads(ws.recv(timeout=0.1))
                except TimeoutError:
                    continue
                except ConnectionClosed:
                    return
                if message["type"] != "command":
                    continue
                self.received.append(message)
                if self.silent:
                    continue
                time.sleep(self.delay_s)
                ws.send(json.dumps({"type": "ack", "seq": message["seq"], "robot_ms": round(self.delay_s * 1000)}))
                self.acked.append((message["seq"], time.time()))
                self.done = message["seq"]
                if self.stop_after is not None and message["seq"] >= self.stop_after:
                    return
