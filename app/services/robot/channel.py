"""The robot in the loop (docs/robot.md): a session's robot commands, its key and its waiting.

The robot's command stream is not stored: it is derived from the session's event log, in log
order, one command per ``step`` (a move), ``episode_end`` (back to the start) and ``finished``
(the greedy walk) entry, numbered from 1. The log is append-only, so the stream is the same on
every read and in every server process, and a controller that says which number it has done gets
exactly the commands after it. Only the acknowledgements are stored (``robot_acks``).

A study with ``robot_wait`` withholds a session's next question while its robot has not
acknowledged every move and reset logged so far, and holds a finished session's completion page
until the robot has driven the greedy walk; sessions without a robot key never wait.

A controller is online while the server hears from it: its hello, acknowledgements and pings
(every ``PING_S``) refresh its link's ``seen_at``, nothing the server does on its own. The stored
``seen_at`` is also the channel's claim on the key: a channel whose claim another controller has
replaced (after ``OFFLINE_AFTER_S`` of silence) is closed, so at most one channel drives a robot.
"""

from __future__ import annotations

import hashlib
import secrets
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.core.gridworld import Action, GridMap
from app.db import robot as db_robot
from app.db import sessions as stored_sessions
from app.db.models import ParticipantSession, RobotAck, RobotLink, SessionEvent, Study, utc_now
from app.errors import AppError, Conflict, Forbidden, NotFound
from app.languages import N_
from app.services.participant.events import LogEvent
from app.services.participant.transactions import transaction

Factory = sessionmaker[Session]
PING_S = 2.0  # a controller pings this often when it has nothing else to say (jpal robot does)
OFFLINE_AFTER_S = 3 * PING_S  # a controller not heard from for this long is offline; its channel is closed
MOVING_MESSAGE = "The robot is moving…"
OFFLINE_MESSAGE = "The robot is not connected. Please tell the experimenter; the session goes on when it is back."
# A finished session whose robot still drives (docs/robot.md): the page translates these (N_).
FINISHING_MESSAGE = N_("The robot is driving the last moves and the way the agent learned. Please wait…")
FINISHING_LATE_MESSAGE = N_("The robot has not finished in time. Please tell the experimenter; you can continue now.")
FINISHING_OFFLINE_MESSAGE = N_("The robot is not connected. Please tell the experimenter; you can continue now.")


class RobotError(AppError):
    """A domain error of the robot channel."""


class RobotKeyInUse(RobotError, Conflict):
    """Another controller is connected with this key: one robot per session (docs/robot.md)."""


class RobotKeyTakenOver(RobotError, Conflict):
    """This channel was silent so long that another controller has taken the key."""


class RobotKeyInvalid(RobotError, Forbidden):
    """No session has this robot key."""


class RobotSessionNotFound(RobotError, NotFound):
    """The robot's session is gone."""


class RobotAckOutOfOrder(RobotError, Conflict):
    """An acknowledgement that skips a command."""


class RobotMoving(RobotError, Conflict):
    """An answer to a question the participant cannot see yet: the robot has not finished."""


def hash_key(key: str) -> str:
    return hashlib.sha256(key.encode("utf-8")).hexdigest()


def new_robot_key(factory: Factory, session_id: int) -> str:
    """A fresh robot key for the session (shown once; only its hash is stored); an older key of
    the session stops working."""
    key = "robot-" + secrets.token_urlsafe(24)
    with factory() as db, db.begin():
        if stored_sessions.session_by_id(db, session_id) is None:
            raise RobotSessionNotFound(f"no session has id {session_id}")
        db_robot.replace_link(db, session_id, hash_key(key))
    return key


# ---- the command stream ------------------------------------------------------------------------


def _move(payload: dict[str, Any]) -> dict[str, Any]:
    action = int(payload["action"])
    return {
        "from": payload["from"],
        "to": payload["to"],
        "action": action,
        "direction": Action(action).name.lower(),
        "bump": payload["from"] == payload["to"],  # into a wall: the agent stayed where it was
    }


def command_of(event: SessionEvent, seq: int, start: list[int], walk_of_finished: Any = None) -> dict[str, Any]:
    """The robot command of one command-bearing log entry (see ``db_robot.COMMAND_EVENTS``); a
    "Show me!" drives the greedy walk logged with the session's end (``walk_of_finished``)."""
    payload = event.payload
    if event.event_type == "step":
        return {
            "seq": seq,
            "command": "move",
            "episode": payload["episode"],
            "step": payload["step"],
            **_move(payload),
            "drowned": payload["drowned"],
            "goal": payload["goal"],
            "query_index": event.query_index,
        }
    if event.event_type == "episode_end":
        return {
            "seq": seq,
            "command": "reset",
            "episode": payload["episode"],
            "drowned": payload["drowned"],
            "to": start,
            "query_index": event.query_index,
        }
    walk = payload.get("greedy_walk") if event.event_type == "finished" else walk_of_finished
    moves = [_move(m) for m in walk] if isinstance(walk, list) else []
    return {"seq": seq, "command": "greedy_walk", "from": start, "moves": moves, "query_index": event.query_index}


@dataclass
class StreamCursor:
    """How far a reader of a session's command stream has got: the last log entry read and the
    number of commands it held."""

    event_seq: int = -1
    commands: int = 0
    start: list[int] = field(default_factory=list)
    greedy_walk: Any = None  # of the finished entry, once read


def commands_after(db: Session, session_id: int, cursor: StreamCursor) -> list[dict[str, Any]]:
    """The commands logged since ``cursor`` (which is moved on past them)."""
    commands = []
    for event in db_robot.command_events_after(db, session_id, cursor.event_seq):
        cursor.commands += 1
        cursor.event_seq = event.seq
        if event.event_type == "finished":
            cursor.greedy_walk = event.payload.get("greedy_walk")
        commands.append(command_of(event, cursor.commands, cursor.start, cursor.greedy_walk))
    return commands


def command_stream(factory: Factory, session_id: int) -> list[dict[str, Any]]:
    """Every command of a session so far, from 1 (what a controller starting from 0 receives)."""
    with factory() as db:
        participant_session = stored_sessions.session_by_id(db, session_id)
        if participant_session is None:
            return []
        return commands_after(db, session_id, StreamCursor(start=_start_of(participant_session)))


def _start_of(participant_session: ParticipantSession) -> list[int]:
    start = GridMap.from_ascii(participant_session.map_art.split("\n")).start
    return [int(start[0]), int(start[1])]


class NothingToShow(RobotError, Conflict):
    """ "Show me!" before the session has finished."""


def show_me(factory: Factory, session_id: int) -> list[dict[str, Any]]:
    """ "Show me!": the finished session's greedy walk, logged again (``show_me``) so that its
    robot drives it once more; returns the walk's moves for the screen."""
    with factory() as db, db.begin():
        participant_session = stored_sessions.session_for_update(db, session_id)
        if participant_session is None:
            raise RobotSessionNotFound(f"no session has id {session_id}")
        finished = db_robot.finished_event(db, session_id)
        walk = finished.payload.get("greedy_walk") if finished is not None else None
        if not isinstance(walk, list):
            raise NothingToShow("the session has no learned walk to show (it is not finished)")
        stored_sessions.append_events(
            db, participant_session, [LogEvent("show_me", None, {"requested_at": utc_now().isoformat()})]
        )
        return [_move(m) for m in walk]


def show_me_for_token(factory: Factory, token_hash: str) -> list[dict[str, Any]]:
    with factory() as db:
        participant_session = stored_sessions.session_by_token_hash(db, token_hash)
        if participant_session is None:
            raise RobotSessionNotFound("no session has this link")
        session_id = participant_session.id
    return show_me(factory, session_id)


# ---- the channel (a connected controller) ------------------------------------------------------


@dataclass
class Channel:
    """One controller's open channel: its session and when the server last heard from it, as
    stored in the link's ``seen_at`` (the channel's claim on the key: see the module's doc)."""

    session_id: int
    heard_at: datetime


@dataclass(frozen=True)
class RobotConnection:
    channel: Channel
    grid_art: list[str]
    resume_after: int  # the controller gets the commands after this one

    @property
    def session_id(self) -> int:
        return self.channel.session_id


def connect(factory: Factory, key: str, done: int) -> RobotConnection:
    """A controller connects with its key, saying it has done commands up to ``done``. Commands
    it did that the server never saw acknowledged are recorded (without a time), so that none is
    sent twice; it resumes after the later of its ``done`` and the stored acknowledgements."""
    with factory() as db, db.begin():
        link = db_robot.link_by_key_hash(db, hash_key(key), lock=True)
        if link is None:
            raise RobotKeyInvalid("this robot key is not valid (ask the experimenter for the session's robot key)")
        participant_session = stored_sessions.session_by_id(db, link.session_id, lock=True)
        assert participant_session is not None
        if _online(link.connected, link.seen_at, utc_now()):
            raise RobotKeyInUse(
                "another controller is connected with this robot key; stop it first (a controller is let "
                f"go once the server has not heard from it for {OFFLINE_AFTER_S:g} s)"
            )
        acked = db_robot.last_acked(db, link.session_id)
        if done > acked:
            stream = {c["seq"]: c for c in command_stream_in(db, participant_session)}
            for seq in range(acked + 1, min(done, len(stream)) + 1):
                db_robot.add_ack(db, RobotAck(session_id=link.session_id, seq=seq, command=stream[seq]["command"]))
            acked = max(acked, min(done, len(stream)))
        link.connected, link.seen_at = True, utc_now()
        channel = Channel(link.session_id, link.seen_at)
        return RobotConnection(channel, participant_session.map_art.split("\n"), acked)


def command_stream_in(db: Session, participant_session: ParticipantSession) -> list[dict[str, Any]]:
    return commands_after(db, participant_session.id, StreamCursor(start=_start_of(participant_session)))


def new_cursor(factory: Factory, session_id: int) -> StreamCursor:
    with factory() as db:
        participant_session = stored_sessions.session_by_id(db, session_id)
        assert participant_session is not None
        return StreamCursor(start=_start_of(participant_session))


def read_commands(factory: Factory, session_id: int, cursor: StreamCursor) -> list[dict[str, Any]]:
    with factory() as db:
        return commands_after(db, session_id, cursor)


def record_ack(
    factory: Factory,
    session_id: int,
    seq: int,
    command: str,
    robot_ms: int | None,
    reported_ms: int | None,
    channel: Channel | None = None,
) -> bool:
    """Store the acknowledgement of command ``seq``; False for a repeat of an acknowledged one.
    Acknowledgements come in order: skipping one is refused. ``channel``: the open channel it
    came on, which has been heard from (``RobotKeyTakenOver`` if it is no longer the key's)."""
    with factory() as db, db.begin():
        if channel is not None:
            _hear(db, channel)
        acked = db_robot.last_acked(db, session_id)
        if seq <= acked:
            return False
        if seq != acked + 1:
            raise RobotAckOutOfOrder(f"command {seq} acknowledged before command {acked + 1}")
        db_robot.add_ack(
            db,
            RobotAck(session_id=session_id, seq=seq, command=command, robot_ms=robot_ms, reported_ms=reported_ms),
        )
        return True


def heard_from(factory: Factory, channel: Channel) -> None:
    """The controller said something (a ping): it is online for ``OFFLINE_AFTER_S`` more."""
    with factory() as db, db.begin():
        _hear(db, channel)


def _hear(db: Session, channel: Channel) -> None:
    link = db_robot.link_of_session(db, channel.session_id, lock=True)
    if link is None or not _owns(link, channel):
        raise RobotKeyTakenOver(
            "another controller took this robot key after this one was silent for "
            f"{OFFLINE_AFTER_S:g} s (or the key was replaced)"
        )
    link.connected, link.seen_at = True, utc_now()
    channel.heard_at = link.seen_at


def release(factory: Factory, channel: Channel) -> None:
    """The channel closed: the robot is offline at once, unless another controller holds the key."""
    with factory() as db, db.begin():
        link = db_robot.link_of_session(db, channel.session_id, lock=True)
        if link is not None and _owns(link, channel):
            link.connected = False


def _owns(link: RobotLink, channel: Channel) -> bool:
    return link.seen_at is not None and _aware(link.seen_at) == _aware(channel.heard_at)


# ---- waiting for the robot ---------------------------------------------------------------------


@dataclass(frozen=True)
class RobotState:
    """What a participant's state says about the robot. ``status``: none (no robot key, or a
    study that does not wait), idle (every command done), moving, late (past the study's
    timeout) or offline (no controller heard from). ``pending`` of a finished session: its
    robot has not yet driven the greedy walk (the completion page waits, or lets go if late or
    offline)."""

    status: str
    pending: bool
    message: str | None
    shows_position: bool = False

    def json(self) -> dict[str, Any]:
        return {"robot_status": self.status, "robot_pending": self.pending, "robot_message": self.message}


NO_ROBOT = RobotState("none", False, None)
STUCK = ("late", "offline")  # the monitor flags these


def sessions_with_robot(db: Session, session_ids: list[int]) -> set[int]:
    return db_robot.sessions_with_link(db, session_ids)


def robot_state(db: Session, participant_session: ParticipantSession, now: datetime | None = None) -> RobotState:
    setup = db_robot.robot_setup(db, session_id=participant_session.id)
    return NO_ROBOT if setup is None else _state_of(db, setup, now)


def _state_of(db: Session, setup: db_robot.RobotSetup, now: datetime | None = None) -> RobotState:
    """The robot's state from the session's setup; a session that does not wait (no robot key,
    or a study without ``robot_wait``: most sessions) costs no further query."""
    if not setup.has_link or not setup.robot_wait:
        return NO_ROBOT
    if setup.finished:
        return _finishing_state(db, setup, now or utc_now())
    shows, session_id = setup.shows_position, setup.session_id
    acked = db_robot.last_acked(db, session_id)
    now = now or utc_now()
    online = _online(setup.connected, setup.seen_at, now)
    if acked >= db_robot.waited_command_count(db, session_id):
        # nothing to wait for: the session goes on, but the monitor sees a robot not (yet) there
        return RobotState("idle" if online else "offline", False, None, shows)
    if not online:
        return RobotState("offline", True, OFFLINE_MESSAGE, shows)
    issued = db_robot.command_time(db, session_id, acked, db_robot.WAITED_EVENTS)
    if issued is not None and now - _aware(issued) > timedelta(seconds=setup.timeout_s):
        return RobotState("late", True, _late_message(setup.timeout_s), shows)
    return RobotState("moving", True, MOVING_MESSAGE, shows)


def _finishing_state(db: Session, setup: db_robot.RobotSetup, now: datetime) -> RobotState:
    """A finished session: pending until the robot has driven every command up to the greedy
    walk (the last moves, the last reset, the walk). The walk may take the study's timeout once
    per move of it. Once it is driven the robot is idle, connected or not (``jpal robot`` ends
    there); late or offline before, the page lets the participant go on."""
    session_id, acked = setup.session_id, db_robot.last_acked(db, setup.session_id)
    final = db_robot.final_command_number(db, session_id)
    if acked >= final:
        return RobotState("idle", False, None, setup.shows_position)
    if not _online(setup.connected, setup.seen_at, now):
        return RobotState("offline", True, FINISHING_OFFLINE_MESSAGE, setup.shows_position)
    timeout_s = setup.timeout_s
    if acked == final - 1:  # the greedy walk itself: one timeout per move
        finished = db_robot.finished_event(db, session_id)
        walk = finished.payload.get("greedy_walk") if finished is not None else None
        timeout_s *= max(1, len(walk) if isinstance(walk, list) else 0)
    issued = db_robot.command_time(db, session_id, acked, db_robot.COMMAND_EVENTS)
    if issued is not None and now - _aware(issued) > timedelta(seconds=timeout_s):
        return RobotState("late", True, FINISHING_LATE_MESSAGE, setup.shows_position)
    return RobotState("moving", True, FINISHING_MESSAGE, setup.shows_position)


def _late_message(timeout_s: int) -> str:
    return (
        f"The robot has not finished its move within {timeout_s} s. Please tell the "
        "experimenter; the session goes on when the robot is done."
    )


def _online(connected: bool, seen_at: datetime | None, now: datetime) -> bool:
    return connected and seen_at is not None and now - _aware(seen_at) <= timedelta(seconds=OFFLINE_AFTER_S)


def _aware(moment: datetime) -> datetime:
    return moment if moment.tzinfo else moment.replace(tzinfo=UTC)  # SQLite returns naive UTC


def state_for_token(factory: Factory, token_hash: str) -> RobotState:
    # read-only: on SQLite a plain transaction would begin with the write lock (app.db.engine)
    with transaction(factory, read_only=True) as db:
        setup = db_robot.robot_setup(db, token_hash=token_hash)
        return NO_ROBOT if setup is None else _state_of(db, setup)


def with_robot(
    factory: Factory, token_hash: str, state: dict[str, Any], known: RobotState | None = None
) -> dict[str, Any]:
    """The participant state with the robot's fields; while the robot moves the question is
    withheld (``query`` null, ``robot_pending`` true). ``known``: the state ``AnswerShown``
    read with this request's answer; only ``NO_ROBOT`` is reused (an answer cannot make
    a session wait), any other is read again (the answer's moves may have made it pending)."""
    robot = NO_ROBOT if known is NO_ROBOT else state_for_token(factory, token_hash)
    state.update(robot.json())
    if robot.pending:
        state["query"] = None
    elif robot.shows_position and _asks_about_current_state(state.get("query")):
        state["query"]["board_hidden"] = True  # the robot on the floor shows where the agent is
    return state


def _asks_about_current_state(query: dict[str, Any] | None) -> bool:
    return query is not None and query.get("kind") != "episode_gate" and not query.get("after_the_fact")


@dataclass
class AnswerShown:
    """The robot check of one answer, run on the session row in the transaction that reads it
    for the answer (``SessionManager.submit``'s ``check``): an answer to the pending question
    while the robot still moves could not have been given after seeing it, and is refused with
    ``RobotMoving`` (409); repeats of earlier answers pass. ``state``: the robot's state as read
    (None for a repeat), for ``with_robot``. A study that does not wait costs no query."""

    seq: int
    state: RobotState | None = None

    def __call__(self, db: Session, participant_session: ParticipantSession, study: Study) -> None:
        if self.seq != participant_session.answers_count or participant_session.status == "finished":
            return  # a repeat, or an answer to a finished session (refused as such)
        robot = _state_of(db, db_robot.setup_of(db, participant_session, study)) if study.robot_wait else NO_ROBOT
        if robot.pending:
            raise RobotMoving(
                f"question {self.seq} is not shown yet: the robot has not finished its moves ({robot.status})"
            )
        self.state = robot


# ---- the robot's time (analysis) ---------------------------------------------------------------


@dataclass(frozen=True)
class RobotTime:
    """One session's robot time: how many commands it acknowledged, their total and per-move
    median time, and the session's duration from its first answer to its end (or last activity)."""

    session_id: int
    algorithm: str
    status: str
    commands: int
    robot_s: float
    move_median_ms: float | None
    session_s: float | None


def robot_times(factory: Factory, study_id: int) -> list[RobotTime]:
    """Per session of the study with acknowledged robot commands (the paper's "time to complete
    training with the robot" is ``session_s`` of the finished ones)."""
    with factory() as db:
        acks = db_robot.acks_of_study(db, study_id)
        by_session: dict[int, list[RobotAck]] = {}
        for ack in acks:
            by_session.setdefault(ack.session_id, []).append(ack)
        rows = []
        for session_id, session_acks in by_session.items():
            participant_session = stored_sessions.session_by_id(db, session_id)
            assert participant_session is not None
            rows.append(_robot_time(participant_session, session_acks))
    return rows


def _robot_time(participant_session: ParticipantSession, acks: list[RobotAck]) -> RobotTime:
    timed = [a.robot_ms for a in acks if a.robot_ms is not None]
    moves = sorted(a.robot_ms for a in acks if a.robot_ms is not None and a.command == "move")
    median = None if not moves else (moves[(len(moves) - 1) // 2] + moves[len(moves) // 2]) / 2
    started = participant_session.started_at
    ended = participant_session.finished_at or participant_session.last_activity_at
    duration = None if started is None or ended is None else (_aware(ended) - _aware(started)).total_seconds()
    return RobotTime(
        participant_session.id,
        participant_session.algorithm,
        participant_session.status,
        len(acks),
        sum(timed) / 1000,
        median,
        duration,
    )
