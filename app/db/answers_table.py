"""SQL of the per-question tables (answers.csv, preferences JSONL, participant quality): sessions
in id order, a batch at a time, and the log events that describe their questions."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import UTC, datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.db.models import ParticipantSession, RobotLink, SessionEvent, Study

# The events a question's row is made of, and those that place it in its episode.
QUESTION_EVENT_TYPES = ("query_served", "answer", "answer_refused", "step", "episode_end")


def session_batch(
    db: Session, study_id: int | None, after_id: int, limit: int, include_preview: bool = False
) -> Sequence[ParticipantSession]:
    """Up to ``limit`` sessions with id > ``after_id`` (of one study, or all), in id order;
    preview sessions only if asked."""
    query = select(ParticipantSession).where(ParticipantSession.id > after_id)
    if not include_preview:
        query = query.where(ParticipantSession.preview.is_(False))
    if study_id is not None:
        query = query.where(ParticipantSession.study_id == study_id)
    return db.scalars(query.order_by(ParticipantSession.id).limit(limit)).all()


def question_events(db: Session, session_ids: Sequence[int]) -> Sequence[SessionEvent]:
    """The question, answer, step and episode-end events of the sessions, in (session, seq) order."""
    query = (
        select(SessionEvent)
        .where(SessionEvent.session_id.in_(session_ids), SessionEvent.event_type.in_(QUESTION_EVENT_TYPES))
        .order_by(SessionEvent.session_id, SessionEvent.seq)
    )
    return db.scalars(query).all()


def board_hidden_since(db: Session, session_ids: Sequence[int]) -> dict[int, datetime]:
    """For each session whose participant page hides the agent (a robot key, in a study that
    waits for its robot and lets the robot show the position): when its robot key was made.
    Only the newest key is kept, so a session given a second key counts from that one."""
    query = (
        select(RobotLink.session_id, RobotLink.created_at)
        .join(ParticipantSession, ParticipantSession.id == RobotLink.session_id)
        .join(Study, Study.id == ParticipantSession.study_id)
        .where(RobotLink.session_id.in_(session_ids), Study.robot_wait, Study.robot_shows_position)
    )
    return {session_id: _aware(made) for session_id, made in db.execute(query)}


def _aware(moment: datetime) -> datetime:
    return moment if moment.tzinfo else moment.replace(tzinfo=UTC)  # SQLite returns naive UTC


def refused_counts(db: Session, session_ids: Sequence[int]) -> dict[tuple[int, int], int]:
    """The logged refused answers of each (session, question): at most the study's refusal cap
    (past it refusals are only counted in the session's misses)."""
    query = (
        select(SessionEvent.session_id, SessionEvent.query_index, func.count())
        .where(SessionEvent.session_id.in_(session_ids), SessionEvent.event_type == "answer_refused")
        .group_by(SessionEvent.session_id, SessionEvent.query_index)
    )
    rows = db.execute(query)
    return {(session_id, index): int(count) for session_id, index, count in rows if index is not None}
