"""`jpal robot`: the robot's side of the robot channel (docs/robot.md).

The controller connects to a session's channel with its robot key, drives each command it
receives with a driver, and acknowledges it with the time driving took. It remembers the last
command it finished and says so when it reconnects, so that a dropped connection loses nothing
and repeats nothing. Drivers: ``print`` (logs each command; no hardware) and ``thymio`` (a
Thymio II through its Python client ``tdmclient``: ``pip install 'jpal-ha-lab[thymio]'``).
"""

from __future__ import annotations

import json
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol

from app.core.gridworld import WALL, WATER, GridMap

RECONNECT_S = (0.5, 10.0)  # first and longest wait between reconnection attempts
PING_S = 2.0  # the server counts a controller offline after 6 s without a word (app.services.robot.channel)
DIRECTIONS = ("up", "right", "down", "left")  # clockwise: a quarter turn right is +1
DELTAS = {"up": (-1, 0), "right": (0, 1), "down": (1, 0), "left": (0, -1)}


class ControllerError(ValueError):
    """A controller that cannot run (a bad calibration file, no tdmclient, a refused key); a
    ValueError so that the CLI reports it in one line."""


class _WalkDriven(Exception):
    """Internal: the session's greedy walk is driven; the controller's work is done."""


class Driver(Protocol):
    def start(self, grid: GridMap) -> None: ...
    def drive(self, command: dict[str, Any]) -> None: ...


# ---- the print driver --------------------------------------------------------------------------


class PrintDriver:
    """Logs each command as one line (``log``: print by default)."""

    def __init__(self, log: Callable[[str], None] = print) -> None:
        self.log = log

    def start(self, grid: GridMap) -> None:
        self.log(f"grid {grid.shape[0]}x{grid.shape[1]}, start {list(grid.start)}")

    def drive(self, command: dict[str, Any]) -> None:
        self.log(describe(command))


def describe(command: dict[str, Any]) -> str:
    seq, kind = command["seq"], command["command"]
    if kind == "move":
        what = "wall bump, not driven" if command["bump"] else "drowned" if command["drowned"] else ""
        what = what or ("goal" if command["goal"] else "")
        return f"#{seq} move {command['direction']} {command['from']} -> {command['to']}" + (
            f" ({what})" if what else ""
        )
    if kind == "reset":
        return f"#{seq} reset: back to the start {command['to']}"
    return f"#{seq} greedy walk of {len(command['moves'])} moves from {command['from']}"


# ---- the Thymio II driver ----------------------------------------------------------------------


@dataclass(frozen=True)
class Calibration:
    """How the Thymio covers the floor's grid: one cell is ``cell_mm`` long, driven at motor
    target ``speed`` it moves ``mm_per_s``, a quarter turn at that speed takes ``quarter_turn_s``;
    ``heading`` is where it faces on the start cell."""

    cell_mm: float = 150.0
    speed: int = 200
    mm_per_s: float = 65.0
    quarter_turn_s: float = 1.1
    heading: str = "up"

    @classmethod
    def load(cls, path: Path | None) -> Calibration:
        if path is None or not path.exists():
            return cls()
        try:
            values = json.loads(path.read_text(encoding="utf-8"))
            calibration = cls(**values)
        except (ValueError, TypeError) as error:
            raise ControllerError(f"{path}: not a calibration file ({error})") from error
        if calibration.heading not in DIRECTIONS or min(calibration.cell_mm, calibration.mm_per_s) <= 0:
            raise ControllerError(f"{path}: heading is one of {', '.join(DIRECTIONS)}; lengths are positive")
        if not 0 < calibration.speed <= 500 or calibration.quarter_turn_s <= 0:  # 500: the Thymio's maximum
            raise ControllerError(f"{path}: speed is 1 to 500 and quarter_turn_s positive")
        return calibration

    def save(self, path: Path) -> None:
        path.write_text(json.dumps(asdict(self), indent=2) + "\n", encoding="utf-8")

    @property
    def cell_s(self) -> float:
        return self.cell_mm / self.mm_per_s


class ThymioDriver:
    """Drives a locked ``tdmclient`` node with its motor targets (``motor.left.target``,
    ``motor.right.target``): one cell straight on, quarter turns on the spot. ``run`` runs one of
    the node's coroutines to completion (tdmclient's ``aw``); ``sleep`` waits while driving."""

    def __init__(self, node: Any, run: Callable[[Any], Any], sleep: Callable[[float], None], calibration: Calibration):
        self.node, self.run, self.sleep, self.calibration = node, run, sleep, calibration
        self.heading = calibration.heading
        self.position: tuple[int, int] = (0, 0)
        self.grid: GridMap | None = None

    def start(self, grid: GridMap) -> None:
        """On the first connection the robot stands on the start cell; on a reconnection it is
        where the last driven command left it."""
        if self.grid is None:
            self.grid, self.position, self.heading = grid, grid.start, self.calibration.heading
        self._motors(0, 0)

    def drive(self, command: dict[str, Any]) -> None:
        kind = command["command"]
        if kind == "move":
            self._move(command)
        elif kind == "reset":
            self._go_to(tuple(command["to"]))
            self._face(self.calibration.heading)
            self._leds(0, 0, 0)
        else:  # the greedy walk: from the start (again, after a "Show me!")
            self._go_to(tuple(command["from"]))
            for move in command["moves"]:
                self._move(move)

    def _move(self, move: dict[str, Any]) -> None:
        if move["from"] == move["to"]:
            return  # into a wall: the agent stayed; as in the published study, not driven
        self._face(move["direction"])
        self._forward()
        self.position = (int(move["to"][0]), int(move["to"][1]))
        if move.get("drowned"):
            self._leds(32, 0, 0)  # red until the reset drives it back

    def _go_to(self, target: tuple[int, ...]) -> None:
        for direction in self._path(self.position, (target[0], target[1])):
            self._face(direction)
            self._forward()
            delta = DELTAS[direction]
            self.position = (self.position[0] + delta[0], self.position[1] + delta[1])

    def _path(self, origin: tuple[int, int], target: tuple[int, int]) -> list[str]:
        """The shortest way over dry cells (a breadth-first search; it may leave water)."""
        assert self.grid is not None
        rows, cols = self.grid.shape
        came: dict[tuple[int, int], tuple[tuple[int, int], str] | None] = {origin: None}
        queue = deque([origin])
        while queue:
            cell = queue.popleft()
            if cell == target:
                break
            for direction, (dr, dc) in DELTAS.items():
                nxt = (cell[0] + dr, cell[1] + dc)
                inside = 0 <= nxt[0] < rows and 0 <= nxt[1] < cols
                if inside and nxt not in came and int(self.grid.terrain[nxt]) not in (WALL, WATER):
                    came[nxt] = (cell, direction)
                    queue.append(nxt)
        if target not in came:
            raise ControllerError(f"no dry way from {list(origin)} to {list(target)}")
        steps: list[str] = []
        cell = target
        while (previous := came[cell]) is not None:
            cell, direction = previous
            steps.append(direction)
        return steps[::-1]

    def _face(self, direction: str) -> None:
        turns = (DIRECTIONS.index(direction) - DIRECTIONS.index(self.heading)) % 4
        speed = self.calibration.speed
        for _ in range(1 if turns == 3 else turns):  # three right turns are one left turn
            left, right = (-speed, speed) if turns == 3 else (speed, -speed)
            self._timed(left, right, self.calibration.quarter_turn_s)
        self.heading = direction

    def _forward(self) -> None:
        self._timed(self.calibration.speed, self.calibration.speed, self.calibration.cell_s)

    def _timed(self, left: int, right: int, seconds: float) -> None:
        self._motors(left, right)
        self.sleep(seconds)
        self._motors(0, 0)

    def _motors(self, left: int, right: int) -> None:
        self.run(self.node.set_variables({"motor.left.target": [left], "motor.right.target": [right]}))

    def _leds(self, red: int, green: int, blue: int) -> None:
        self.run(self.node.set_variables({"leds.top": [red, green, blue]}))


def calibration_drive(driver: ThymioDriver) -> None:
    """`jpal robot --calibrate`: one cell straight on, then one quarter turn right."""
    driver._motors(0, 0)
    driver._forward()
    driver._face(DIRECTIONS[(DIRECTIONS.index(driver.heading) + 1) % 4])


@contextmanager
def thymio_session() -> Iterator[tuple[Any, Callable[[Any], Any], Callable[[float], None]]]:
    """The first Thymio of the local Thymio Device Manager, locked: (node, run, sleep)."""
    try:
        from tdmclient import ClientAsync, aw
    except ImportError as error:
        raise ControllerError(
            "the thymio driver needs tdmclient: pip install 'jpal-ha-lab[thymio]'"
            " (in a source checkout: pip install '.[thymio]')"
        ) from error
    with ClientAsync() as client:
        node = aw(client.wait_for_node())
        aw(node.lock())
        try:
            yield node, aw, lambda seconds: aw(client.sleep(seconds))
        finally:
            aw(node.set_variables({"motor.left.target": [0], "motor.right.target": [0]}))
            aw(node.unlock())


# ---- the channel -------------------------------------------------------------------------------


@dataclass
class Controller:
    """Runs the channel for ``driver`` until the session's greedy walk is driven (or ``stop``)."""

    url: str
    key: str
    driver: Driver
    done: int = 0
    log: Callable[[str], None] = print
    stop_after_walk: bool = True  # False: stay for the "Show me!" walks

    def run(self, reconnect: bool = True) -> int:
        """Drive commands until the greedy walk; returns the last command done."""
        wait = RECONNECT_S[0]
        while True:
            try:
                if self._connection():
                    return self.done
                wait = RECONNECT_S[0]
            except OSError as error:
                self.log(f"cannot reach {self.url}: {error}")
            if not reconnect:
                return self.done
            time.sleep(wait)
            wait = min(wait * 2, RECONNECT_S[1])

    def _connection(self) -> bool:
        from websockets.exceptions import ConnectionClosed
        from websockets.sync.client import connect

        try:
            with connect(self.url) as ws:
                return self._session(ws)
        except ConnectionClosed:
            self.log("connection closed; reconnecting")
        return False

    def _session(self, ws: Any) -> bool:
        """One connection: hello, welcome, then drive and acknowledge; True once the walk is driven."""
        ws.send(json.dumps({"type": "hello", "key": self.key, "done": self.done}))
        welcome = json.loads(ws.recv(timeout=30))
        if welcome.get("type") != "welcome":
            raise ControllerError(welcome.get("message", "the server refused the connection"))
        self.done = max(self.done, int(welcome["resume_after"]))
        self.driver.start(GridMap.from_ascii(welcome["grid"]))
        self.log(f"connected to session {welcome['session']}; resuming after command {self.done}")
        try:
            with pinging(ws):
                for raw in ws:
                    message = json.loads(raw)
                    if message.get("type") == "command" and message["seq"] > self.done:
                        self._drive(ws, message)
        except _WalkDriven:
            return True
        return False

    def _drive(self, ws: Any, command: dict[str, Any]) -> None:
        began = time.monotonic()
        self.driver.drive(command)
        robot_ms = round((time.monotonic() - began) * 1000)
        ws.send(json.dumps({"type": "ack", "seq": command["seq"], "robot_ms": robot_ms}))
        self.done = command["seq"]
        if command["command"] == "greedy_walk" and self.stop_after_walk:
            raise _WalkDriven


@contextmanager
def pinging(ws: Any, every_s: float = PING_S) -> Iterator[None]:
    """A ping every ``every_s`` from a thread of its own while the block runs, also while a command
    is being driven (a greedy walk takes longer than the server waits for a word). websockets'
    threading connection lets two threads send whole messages."""
    from websockets.exceptions import ConnectionClosed

    stop = threading.Event()

    def ping() -> None:
        while not stop.wait(every_s):
            try:
                ws.send(json.dumps({"type": "ping"}))
            except ConnectionClosed:
                return

    thread = threading.Thread(target=ping, name="robot-ping", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(timeout=every_s + 1)
