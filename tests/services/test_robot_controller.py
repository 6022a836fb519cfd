"""The robot's controller drivers (app/services/robot/controller.py): the Thymio driver against a
stand-in for a tdmclient node (the same method and variable names), and the calibration file."""

from __future__ import annotations

import json
import threading

import pytest

from app.core.gridworld import GridMap
from app.services.robot.controller import (
    Calibration,
    ControllerError,
    PrintDriver,
    ThymioDriver,
    calibration_drive,
    pinging,
)

MAP = GridMap.from_ascii(["#####", "#A.G#", "#WWW#", "#####"])


class StandInNode:
    """What the driver uses of a locked tdmclient ``ClientAsyncNode``: ``set_variables`` (a
    coroutine) with ``motor.left.target``/``motor.right.target``/``leds.top`` lists."""

    def __init__(self, log: list) -> None:
        self.log = log

    async def set_variables(self, variables: dict[str, list[int]]) -> None:
        if "motor.left.target" in variables:
            self.log.append(("motors", variables["motor.left.target"][0], variables["motor.right.target"][0]))
        else:
            self.log.append(("leds", *variables["leds.top"]))


def run_to_end(coroutine):
    """What tdmclient's ``aw`` does for the stand-in's coroutines: run one to its end."""
    try:
        coroutine.send(None)
    except StopIteration as done:
        return done.value
    raise AssertionError("the stand-in's coroutines never suspend")


@pytest.fixture
def driven():
    log: list = []
    calibration = Calibration(cell_mm=120, speed=150, mm_per_s=60, quarter_turn_s=0.9, heading="up")
    driver = ThymioDriver(StandInNode(log), run_to_end, lambda s: log.append(("sleep", s)), calibration)
    driver.start(MAP)
    log.clear()
    return driver, log, calibration


def move(seq, direction, origin, to, drowned=False, goal=False):
    actions = {"up": 0, "down": 1, "left": 2, "right": 3}
    return {
        "seq": seq, "command": "move", "direction": direction, "action": actions[direction], "from": origin, "to": to,
        "bump": origin == to, "drowned": drowned, "goal": goal,
    }  # fmt: skip


def turn(calibration, right=True):
    s = calibration.speed
    return [("motors", s, -s) if right else ("motors", -s, s), ("sleep", calibration.quarter_turn_s), ("motors", 0, 0)]


def forward(calibration):
    s = calibration.speed
    return [("motors", s, s), ("sleep", calibration.cell_mm / calibration.mm_per_s), ("motors", 0, 0)]


def test_a_path_with_a_turn_a_wall_bump_skipped_and_a_drowning_then_reset(driven):
    driver, log, c = driven
    driver.drive(move(1, "right", [1, 1], [1, 2]))  # facing up: a quarter turn right, one cell
    assert log == turn(c) + forward(c)
    log.clear()
    driver.drive(move(2, "up", [1, 2], [1, 2]))  # into the wall: the agent stayed, nothing driven
    assert log == [] and driver.heading == "right"
    driver.drive(move(3, "down", [1, 2], [2, 2], drowned=True))  # into the water, red light
    assert log == turn(c) + forward(c) + [("leds", 32, 0, 0)]
    log.clear()
    driver.drive({"seq": 4, "command": "reset", "to": [1, 1], "drowned": True})
    # back over dry cells: about turn, up one, a quarter turn left, left one, face the start heading
    assert log == turn(c) + turn(c) + forward(c) + turn(c, right=False) + forward(c) + turn(c) + [("leds", 0, 0, 0)]
    assert driver.position == MAP.start and driver.heading == "up"


def test_the_greedy_walk_is_driven_move_by_move(driven):
    driver, log, c = driven
    walk = [move(0, "right", [1, 1], [1, 2]), move(0, "right", [1, 2], [1, 3], goal=True)]
    driver.drive({"seq": 9, "command": "greedy_walk", "from": [1, 1], "moves": walk})
    assert log == turn(c) + forward(c) + forward(c) and driver.position == MAP.goal


def test_the_calibration_drive_is_one_cell_and_one_quarter_turn(driven):
    driver, log, c = driven
    calibration_drive(driver)
    assert log == [("motors", 0, 0), *forward(c), *turn(c)]


def test_a_calibration_file_round_trips_and_bad_ones_are_refused(tmp_path):
    path = tmp_path / "thymio.json"
    Calibration(cell_mm=100, heading="left").save(path)
    assert Calibration.load(path) == Calibration(cell_mm=100, heading="left")
    assert Calibration.load(tmp_path / "missing.json") == Calibration()
    path.write_text(json.dumps({"cell_mm": 100, "heading": "north"}))
    with pytest.raises(ControllerError, match="heading"):
        Calibration.load(path)
    path.write_text(json.dumps({"wheel": 3}))
    with pytest.raises(ControllerError, match="not a calibration file"):
        Calibration.load(path)


def test_the_print_driver_logs_each_command():
    lines: list[str] = []
    driver = PrintDriver(lines.append)
    driver.drive(move(1, "up", [1, 1], [1, 1]))
    driver.drive(move(2, "down", [1, 1], [2, 1], drowned=True))
    driver.drive({"seq": 3, "command": "reset", "to": [1, 1]})
    assert lines == [
        "#1 move up [1, 1] -> [1, 1] (wall bump, not driven)",
        "#2 move down [1, 1] -> [2, 1] (drowned)",
        "#3 reset: back to the start [1, 1]",
    ]


def test_a_show_me_walk_first_drives_back_to_the_start_and_a_reconnect_keeps_the_position(driven):
    driver, log, c = driven
    walk = [move(0, "right", [1, 1], [1, 2]), move(0, "right", [1, 2], [1, 3], goal=True)]
    driver.drive({"seq": 9, "command": "greedy_walk", "from": [1, 1], "moves": walk})
    driver.start(MAP)  # the connection dropped and came back: the robot is still on the goal
    assert driver.position == MAP.goal
    log.clear()
    driver.drive({"seq": 10, "command": "greedy_walk", "from": [1, 1], "moves": walk})
    back = turn(c) + turn(c) + forward(c) + forward(c)  # about turn, two cells left
    assert log == back + turn(c) + turn(c) + forward(c) + forward(c) and driver.position == MAP.goal


class StandInWire:
    """What ``pinging`` uses of a websockets connection: ``send`` of a whole text message."""

    def __init__(self, wanted: int) -> None:
        self.sent: list[dict] = []
        self.enough = threading.Event()
        self.wanted = wanted

    def send(self, text: str) -> None:
        self.sent.append(json.loads(text))
        if len(self.sent) >= self.wanted:
            self.enough.set()


def test_the_controller_pings_while_a_command_is_being_driven():
    """The server counts a controller silent for 6 s as offline (docs/robot.md): the pings go on
    from their own thread while the controller's thread is busy driving, and stop with it."""
    wire = StandInWire(wanted=3)
    with pinging(wire, every_s=0.01):
        assert wire.enough.wait(timeout=30)  # the controller's thread is "driving" here
    after = len(wire.sent)
    assert wire.sent[:3] == [{"type": "ping"}] * 3
    threading.Event().wait(0.05)
    assert len(wire.sent) == after  # no ping once the connection's block is left
