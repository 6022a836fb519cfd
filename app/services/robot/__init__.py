"""The robot in the loop (docs/robot.md): the server's side of the channel (``channel``: robot
keys, the command stream derived from the session's event log, acknowledgements, the robot's
state as the participant page and the monitor show it, "Show me!") and the controller that
drives a robot (``controller``: ``jpal robot``, its drivers and calibration).

It may import ``app.core`` and ``app.db``; it knows no HTTP (the WebSocket is app.web.robot's).
The web and the CLI use only the names exported here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from app.services import lazy_exports

if TYPE_CHECKING:
    from app.services.robot.channel import OFFLINE_AFTER_S as OFFLINE_AFTER_S
    from app.services.robot.channel import PING_S as PING_S
    from app.services.robot.channel import AnswerShown as AnswerShown
    from app.services.robot.channel import Channel as Channel
    from app.services.robot.channel import RobotConnection as RobotConnection
    from app.services.robot.channel import RobotError as RobotError
    from app.services.robot.channel import RobotKeyInUse as RobotKeyInUse
    from app.services.robot.channel import RobotKeyInvalid as RobotKeyInvalid
    from app.services.robot.channel import RobotKeyTakenOver as RobotKeyTakenOver
    from app.services.robot.channel import RobotState as RobotState
    from app.services.robot.channel import connect as connect
    from app.services.robot.channel import heard_from as heard_from
    from app.services.robot.channel import new_cursor as new_cursor
    from app.services.robot.channel import new_robot_key as new_robot_key
    from app.services.robot.channel import read_commands as read_commands
    from app.services.robot.channel import record_ack as record_ack
    from app.services.robot.channel import release as release
    from app.services.robot.channel import robot_times as robot_times
    from app.services.robot.channel import show_me as show_me
    from app.services.robot.channel import show_me_for_token as show_me_for_token
    from app.services.robot.channel import with_robot as with_robot
    from app.services.robot.controller import Calibration as Calibration
    from app.services.robot.controller import Controller as Controller
    from app.services.robot.controller import PrintDriver as PrintDriver
    from app.services.robot.controller import ThymioDriver as ThymioDriver
    from app.services.robot.controller import calibration_drive as calibration_drive
    from app.services.robot.controller import thymio_session as thymio_session

# each submodule and the public names it gives the package (loaded when first asked for)
_EXPORTS: dict[str, tuple[str, ...]] = {
    "channel": (
        "AnswerShown",
        "Channel",
        "OFFLINE_AFTER_S",
        "PING_S",
        "RobotConnection",
        "RobotError",
        "RobotKeyInUse",
        "RobotKeyInvalid",
        "RobotKeyTakenOver",
        "RobotState",
        "connect",
        "heard_from",
        "new_cursor",
        "new_robot_key",
        "read_commands",
        "record_ack",
        "release",
        "robot_times",
        "show_me",
        "show_me_for_token",
        "with_robot",
    ),
    "controller": (
        "Calibration",
        "Controller",
        "PrintDriver",
        "ThymioDriver",
        "calibration_drive",
        "thymio_session",
    ),
}
__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = [
    "OFFLINE_AFTER_S",
    "PING_S",
    "AnswerShown",
    "Calibration",
    "Channel",
    "Controller",
    "PrintDriver",
    "RobotConnection",
    "RobotError",
    "RobotKeyInUse",
    "RobotKeyInvalid",
    "RobotKeyTakenOver",
    "RobotState",
    "ThymioDriver",
    "calibration_drive",
    "connect",
    "heard_from",
    "new_cursor",
    "new_robot_key",
    "read_commands",
    "record_ack",
    "release",
    "robot_times",
    "show_me",
    "show_me_for_token",
    "thymio_session",
    "with_robot",
]
