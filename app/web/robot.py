"""The robot channel (docs/robot.md): a WebSocket per session for the robot's controller, and the
dashboard's button that makes a session's robot key."""

from __future__ import annotations

import asyncio
import json
import time
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Request, WebSocket, WebSocketDisconnect
from fastapi import Path as PathParam
from fastapi.responses import HTMLResponse
from fastapi.templating import Jinja2Templates
from starlette.concurrency import run_in_threadpool

from app.services import robot
from app.web.access import check_session
from app.web.api_errors import error_responses
from app.web.auth import csrf_token
from app.web.deps import CsrfChecked, CurrentExperimenter, session_factory
from app.web.schemas import ShowMe

TEMPLATES = Jinja2Templates(directory=str(Path(__file__).resolve().parents[2] / "templates"))
router = APIRouter()
Id = Annotated[int, PathParam(ge=1, le=2**31 - 1)]
POLL_S = 0.02  # how often the channel looks for new commands in the event log (any server process)
HELLO_TIMEOUT_S = 10.0
MAX_REPORTED_MS = 24 * 3600 * 1000
CLOSE_BAD_KEY = 4403
CLOSE_PROTOCOL = 4400
CLOSE_KEY_IN_USE = 4409  # another controller is connected with the key (or took it from a silent one)
CLOSE_SILENT = 4408  # nothing heard from the controller for robot.OFFLINE_AFTER_S


@router.post("/dashboard/sessions/{session_id}/robot-key", response_class=HTMLResponse, dependencies=[CsrfChecked])
def make_robot_key(request: Request, experimenter: CurrentExperimenter, session_id: Id) -> HTMLResponse:
    """A new robot key for the session, shown once (an older one stops working)."""
    check_session(request, experimenter, session_id, change=True)
    key = robot.new_robot_key(session_factory(request), session_id)
    # From the configured base URL, never the request's Host header (a forged Host would print a
    # command that hands the key to another server).
    channel = request.app.state.settings.base_url.replace("http", "ws", 1).rstrip("/") + "/api/robot"
    context = {"experimenter": experimenter, "csrf": csrf_token(request)}
    response = TEMPLATES.TemplateResponse(
        request, "dashboard/robot_key.html", {**context, "session_id": session_id, "key": key, "channel": channel}
    )
    response.headers["Cache-Control"] = "no-store"  # a secret shown once
    return response


@router.post(
    "/dashboard/sessions/{session_id}/show-me",
    dependencies=[CsrfChecked],
    response_model=ShowMe,
    responses=error_responses(401, 403, 404, 409, 422),
)
def show_me(request: Request, experimenter: CurrentExperimenter, session_id: Id) -> dict[str, Any]:
    """The replay's "Show me!": the finished session's greedy walk, driven by its robot too."""
    check_session(request, experimenter, session_id, change=True)
    return {"moves": robot.show_me(session_factory(request), session_id)}


@router.websocket("/api/robot")
async def robot_channel(websocket: WebSocket) -> None:
    """hello (key, done) → welcome, then commands in order; the controller acks each one."""
    factory = websocket.app.state.manager.session_factory
    await websocket.accept()
    try:
        hello = await asyncio.wait_for(websocket.receive_json(), HELLO_TIMEOUT_S)
        key, done = _hello(hello)
        connection = await run_in_threadpool(robot.connect, factory, key, done)
    except robot.RobotKeyInvalid as error:
        await _refuse(websocket, CLOSE_BAD_KEY, str(error))
        return
    except robot.RobotKeyInUse as error:
        await _refuse(websocket, CLOSE_KEY_IN_USE, str(error))
        return
    except (ValueError, TimeoutError, json.JSONDecodeError) as error:
        await _refuse(websocket, CLOSE_PROTOCOL, str(error) or "expected a hello message first")
        return
    except WebSocketDisconnect:
        return
    await _serve(websocket, factory, connection)


def _hello(message: Any) -> tuple[str, int]:
    if not isinstance(message, dict) or message.get("type") != "hello":
        raise ValueError('the first message must be {"type": "hello", "key": ..., "done": N}')
    key, done = message.get("key"), message.get("done", 0)
    if not isinstance(key, str) or not 1 <= len(key) <= 100:
        raise ValueError("hello needs the robot key")
    if not isinstance(done, int) or isinstance(done, bool) or not 0 <= done <= 10_000_000:
        raise ValueError("done must be the number of the last command the robot finished (0: none)")
    return key, done


async def _refuse(websocket: WebSocket, code: int, message: str) -> None:
    await websocket.send_json({"type": "error", "message": message})
    await websocket.close(code=code)


async def _serve(websocket: WebSocket, factory: Any, connection: robot.RobotConnection) -> None:
    """Send the commands after ``resume_after`` as they are logged; store the acks as they come."""
    session_id = connection.session_id
    await websocket.send_json(
        {"type": "welcome", "session": session_id, "grid": connection.grid_art, "resume_after": connection.resume_after}
    )
    sent: dict[int, tuple[str, float]] = {}  # seq -> (command, when sent), until acknowledged
    last_done = [time.monotonic()]
    sender = asyncio.create_task(_send_commands(websocket, factory, connection, sent))
    try:
        while True:
            # Only what the controller says keeps it online (robot.OFFLINE_AFTER_S): a silent one
            # is offline for the participant and the monitor, and its channel is closed here so
            # that the key it no longer holds drives no second robot.
            message = await asyncio.wait_for(websocket.receive_json(), robot.OFFLINE_AFTER_S)
            await _on_message(websocket, factory, connection.channel, message, sent, last_done)
    except TimeoutError:
        silence = f"nothing heard from the controller for {robot.OFFLINE_AFTER_S:g} s (ping every {robot.PING_S:g} s)"
        await _refuse(websocket, CLOSE_SILENT, silence)
    except (WebSocketDisconnect, RuntimeError):
        pass
    except robot.RobotKeyTakenOver as error:
        await _refuse(websocket, CLOSE_KEY_IN_USE, str(error))
    except (ValueError, robot.RobotError) as error:
        await _refuse(websocket, CLOSE_PROTOCOL, str(error))
    finally:
        sender.cancel()
        await run_in_threadpool(robot.release, factory, connection.channel)


async def _send_commands(
    websocket: WebSocket, factory: Any, connection: robot.RobotConnection, sent: dict[int, tuple[str, float]]
) -> None:
    cursor = await run_in_threadpool(robot.new_cursor, factory, connection.session_id)
    while True:
        for command in await run_in_threadpool(robot.read_commands, factory, connection.session_id, cursor):
            if command["seq"] > connection.resume_after:
                sent[command["seq"]] = (command["command"], time.monotonic())
                await websocket.send_json({"type": "command", **command})
        await asyncio.sleep(POLL_S)


async def _on_message(
    websocket: WebSocket,
    factory: Any,
    channel: robot.Channel,
    message: Any,
    sent: dict[int, tuple[str, float]],
    last_done: list[float],
) -> None:
    if not isinstance(message, dict) or message.get("type") not in ("ack", "ping"):
        raise ValueError('expected {"type": "ack", "seq": N} or {"type": "ping"}')
    if message["type"] == "ping":
        await run_in_threadpool(robot.heard_from, factory, channel)
        await websocket.send_json({"type": "pong"})
        return
    seq, reported = message.get("seq"), message.get("robot_ms")
    if not isinstance(seq, int) or isinstance(seq, bool) or seq not in sent:
        raise ValueError(f"ack of command {seq!r}, which was not sent on this connection")
    if reported is not None and (not isinstance(reported, int) or not 0 <= reported <= MAX_REPORTED_MS):
        raise ValueError("robot_ms must be a whole number of milliseconds")
    command, sent_at = sent.pop(seq)
    now = time.monotonic()
    # the robot works through its queue in order: this command began when it was sent or when
    # the one before it was done, whichever came later
    robot_ms = round((now - max(sent_at, last_done[0])) * 1000)
    last_done[0] = now
    await run_in_threadpool(robot.record_ack, factory, channel.session_id, seq, command, robot_ms, reported, channel)
