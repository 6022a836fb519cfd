"""Queries of the robot channel (docs/robot.md): robot keys, the event-log rows robot commands are
derived from, and the robot's acknowledgements. Callers own the transaction."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime
from typing import NamedTuple

from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from app.db import entry
from app.db.models import ParticipantSession, RobotAck, RobotLink, SessionEvent, Study

# The event types a robot command comes from, in log order: a move, the end of an episode (the
# robot goes back to the start) and the end of the session (the greedy walk).
COMMAND_EVENTS = ("step", "episode_end", "finished", "show_me")  # show_me: "Show me!" drives the walk again
WAITED_EVENTS = ("step", "episode_end")  # the ones a participant's next question waits for


class RobotSetup(NamedTuple):
    """What deciding whether a session waits for its robot needs, read in one query: the
    session's answer count, its study's robot options and its robot key's link (``has_link``
    False: no robot key)."""

    session_id: int
    answers_count: int
    robot_wait: bool
    shows_position: bool
    timeout_s: int
    has_link: bool
    connected: bool
    seen_at: datetime | None
    finished: bool = False  # the session's status is finished


def robot_setup(db: Session, *, token_hash: str | None = None, session_id: int | None = None) -> RobotSetup | None:
    """The session's ``RobotSetup`` (by a token's hash, its own or one given at the entry link,
    or by its id); None if there is no such session."""
    query = (
        select(
            ParticipantSession.id,
            ParticipantSession.answers_count,
            Study.robot_wait,
            Study.robot_shows_position,
            Study.robot_timeout_s,
            RobotLink.id.is_not(None),
            RobotLink.connected,
            RobotLink.seen_at,
            ParticipantSession.status,
        )
        .join(Study, Study.id == ParticipantSession.study_id)
        .outerjoin(RobotLink, RobotLink.session_id == ParticipantSession.id)
    )
    if token_hash is not None:
        query = query.where(ParticipantSession.token_hash == token_hash)
    else:
        query = query.where(ParticipantSession.id == session_id)
    row = db.execute(query).first()
    if row is None and token_hash is not None:  # a token given when the participant came back
        returned = entry.session_by_access_token(db, token_hash)
        return None if returned is None else robot_setup(db, session_id=returned.id)
    if row is None:
        return None
    session, answers, wait, shows, timeout, has_link, connected, seen_at, status = row
    return RobotSetup(
        session,
        answers,
        bool(wait),
        bool(shows),
        int(timeout),
        bool(has_link),
        bool(connected),
        seen_at,
        status == "finished",
    )


def setup_of(db: Session, participant_session: ParticipantSession, study: Study) -> RobotSetup:
    """``robot_setup`` of a session row and its study already read (only its link is queried)."""
    link = link_of_session(db, participant_session.id)
    return RobotSetup(
        participant_session.id,
        participant_session.answers_count,
        bool(study.robot_wait),
        bool(study.robot_shows_position),
        int(study.robot_timeout_s),
        link is not None,
        link is not None and bool(link.connected),
        None if link is None else link.seen_at,
        participant_session.status == "finished",
    )


def link_by_key_hash(db: Session, key_hash: str, lock: bool = False) -> RobotLink | None:
    query = select(RobotLink).where(RobotLink.key_hash == key_hash)
    return db.scalar(query.with_for_update() if lock else query)


def link_of_session(db: Session, session_id: int, lock: bool = False) -> RobotLink | None:
    """The session's robot link; ``lock``: for a read-then-write of its ``seen_at`` claim."""
    query = select(RobotLink).where(RobotLink.session_id == session_id)
    return db.scalar(query.with_for_update() if lock else query)


def sessions_with_link(db: Session, session_ids: Sequence[int]) -> set[int]:
    return set(db.scalars(select(RobotLink.session_id).where(RobotLink.session_id.in_(session_ids))))


def replace_link(db: Session, session_id: int, key_hash: str) -> None:
    """The session's robot key becomes ``key_hash``; an older key stops working."""
    db.execute(delete(RobotLink).where(RobotLink.session_id == session_id))
    db.flush()
    db.add(RobotLink(session_id=session_id, key_hash=key_hash))


def command_events_after(db: Session, session_id: int, after_seq: int) -> Sequence[SessionEvent]:
    """The command-bearing log rows after log entry ``after_seq``, in log order."""
    return db.scalars(
        select(SessionEvent)
        .where(
            SessionEvent.session_id == session_id,
            SessionEvent.seq > after_seq,
            SessionEvent.event_type.in_(COMMAND_EVENTS),
        )
        .order_by(SessionEvent.seq)
    ).all()


def waited_command_count(db: Session, session_id: int) -> int:
    return int(
        db.scalar(
            select(func.count())
            .select_from(SessionEvent)
            .where(SessionEvent.session_id == session_id, SessionEvent.event_type.in_(WAITED_EVENTS))
        )
        or 0
    )


def command_time(db: Session, session_id: int, index: int, kinds: Sequence[str]) -> datetime | None:
    """When the ``index``-th (0-based) command of the event types ``kinds`` was logged."""
    return db.scalar(
        select(SessionEvent.created_at)
        .where(SessionEvent.session_id == session_id, SessionEvent.event_type.in_(kinds))
        .order_by(SessionEvent.seq)
        .offset(index)
        .limit(1)
    )


def final_command_number(db: Session, session_id: int) -> int:
    """The number of a finished session's greedy walk in its command stream (the commands up to
    and including its ``finished`` entry; a "Show me!" comes after it); 0 if not finished."""
    finished_seq = (
        select(SessionEvent.seq)
        .where(SessionEvent.session_id == session_id, SessionEvent.event_type == "finished")
        .scalar_subquery()
    )
    return int(
        db.scalar(
            select(func.count())
            .select_from(SessionEvent)
            .where(
                SessionEvent.session_id == session_id,
                SessionEvent.event_type.in_(COMMAND_EVENTS),
                SessionEvent.seq <= finished_seq,
            )
        )
        or 0
    )


def finished_event(db: Session, session_id: int) -> SessionEvent | None:
    return db.scalar(
        select(SessionEvent).where(SessionEvent.session_id == session_id, SessionEvent.event_type == "finished")
    )


def last_acked(db: Session, session_id: int) -> int:
    """The highest acknowledged command number (0: none)."""
    return int(db.scalar(select(func.max(RobotAck.seq)).where(RobotAck.session_id == session_id)) or 0)


def add_ack(db: Session, ack: RobotAck) -> None:
    db.add(ack)


def acks_of_study(db: Session, study_id: int | None) -> Sequence[RobotAck]:
    """The acknowledgements of a study's sessions (of every study if None), by session and
    number; the experimenter's preview sessions are left out."""
    query = (
        select(RobotAck)
        .join(ParticipantSession, ParticipantSession.id == RobotAck.session_id)
        .where(ParticipantSession.preview.is_(False))
    )
    if study_id is not None:
        query = query.where(ParticipantSession.study_id == study_id)
    return db.scalars(query.order_by(RobotAck.session_id, RobotAck.seq)).all()
