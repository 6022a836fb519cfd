"""A fake robot controller for the tests: speaks the robot channel's protocol (docs/robot.md)
over a real WebSocket, in a thread, acknowledging each command after ``delay_s`` and pinging
every ``ping_s`` as `jpal robot` does."""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from app.services.robot.controller import PING_S


def channel_url(base_url: str) -> str:
    return base_url.replace("http", "ws", 1) + "/api/robot"


@dataclass
class FakeRobot:
    url: str
    key: str
    delay_s: float = 0.0
    done: int = 0  # the last command finished (said in hello)
    acks: bool = True  # False: receives commands and pings, never acknowledges (a stuck robot)
    silent: bool = False  # says hello, then nothing at all: no acknowledgement, no ping
    ping_s: float = PING_S
    stop_after: int | None = None  # hang up after acknowledging this command
    hold: set[str] = field(default_factory=set)  # command kinds not acknowledged until ``go`` is set
    go: threading.Event = field(default_factory=threading.Event)
    received: list[dict[str, Any]] = field(default_factory=list)
    acked: list[tuple[int, float]] = field(default_factory=list)  # (seq, time.time() when sent)
    welcome: dict[str, Any] | None = None
    error: dict[str, Any] | None = None
    closed: int | None = None  # the close code, when the server closed the channel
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
            try:
                self._serve(ws)
            except ConnectionClosed as closed:
                self.closed = closed.rcvd.code if closed.rcvd is not None else None

    def _serve(self, ws: Any) -> None:
        pinged = time.monotonic()
        waiting: list[dict[str, Any]] = []  # received, not yet acknowledged (in order)
        while not self._stop.is_set():
            if not self.silent and time.monotonic() - pinged >= self.ping_s:
                ws.send(json.dumps({"type": "ping"}))
                pinged = time.monotonic()
            try:
                message = json.loads(ws.recv(timeout=0.1))
            except TimeoutError:
                message = None
            if message is not None and message["type"] == "error":
                self.error = message
            if message is not None and message["type"] == "command":
                self.received.append(message)
                waiting.append(message)
            while (
                waiting
                and self.acks
                and not self.silent
                and (waiting[0]["command"] not in self.hold or self.go.is_set())
            ):
                if self._ack(ws, waiting.pop(0)):
                    return

    def _ack(self, ws: Any, command: dict[str, Any]) -> bool:
        """Drive (sleep) and acknowledge; True to hang up (``stop_after``)."""
        time.sleep(self.delay_s)
        ws.send(json.dumps({"type": "ack", "seq": command["seq"], "robot_ms": round(self.delay_s * 1000)}))
        self.acked.append((command["seq"], time.time()))
        self.done = command["seq"]
        return self.stop_after is not None and command["seq"] >= self.stop_after
