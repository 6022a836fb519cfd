"""``jpal robot``: the robot's controller (docs/robot.md), driving a Thymio II or printing."""

from __future__ import annotations

import os
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer


class RobotDriverName(StrEnum):
    print = "print"
    thymio = "thymio"


def robot_command(
    url: Annotated[str | None, typer.Argument(help="The robot channel: ws(s)://HOST/api/robot")] = None,
    driver: Annotated[RobotDriverName, typer.Option(case_sensitive=False)] = RobotDriverName.print,
    calibration: Annotated[Path | None, typer.Option(help="Thymio calibration file (JSON; made if missing).")] = None,
    calibrate: Annotated[bool, typer.Option(help="Drive one cell and one quarter turn with the calibration.")] = False,
    done: Annotated[int, typer.Option(min=0, help="The last command this robot has finished (on a restart).")] = 0,
    stay: Annotated[bool, typer.Option(help="Stay after the greedy walk, for the 'Show me!' walks.")] = False,
) -> None:
    """Drive a session's robot: receive its commands, drive them, acknowledge each (key: JPAL_ROBOT_KEY)."""
    from app.services import robot

    settings = robot.Calibration.load(calibration)

    def keep_calibration() -> None:
        """A missing calibration file is written with the values used, once a Thymio has been
        reached (not before a failure: a missing tdmclient left a default file behind)."""
        if calibration is not None and not calibration.exists():
            settings.save(calibration)

    if calibrate:
        with robot.thymio_session() as (node, run, sleep):
            robot.calibration_drive(robot.ThymioDriver(node, run, sleep, settings))
            keep_calibration()
        return
    if url is None or not url.startswith(("ws://", "wss://")):
        raise typer.BadParameter("give the channel's ws:// or wss:// URL (the dashboard shows it)", param_hint="URL")
    key = os.environ.get("JPAL_ROBOT_KEY", "")  # not a flag: a key on the command line shows in ps
    if not key:
        raise ValueError("set JPAL_ROBOT_KEY to the session's robot key (dashboard or `jpal link --robot`)")
    if driver is RobotDriverName.print:
        robot.Controller(
            url, key, robot.PrintDriver(lambda line: typer.echo(line)), done, stop_after_walk=not stay
        ).run()
        return
    with robot.thymio_session() as (node, run, sleep):
        keep_calibration()
        robot.Controller(url, key, robot.ThymioDriver(node, run, sleep, settings), done, stop_after_walk=not stay).run()
