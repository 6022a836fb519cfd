"""SQL of the per-question tables (answers.csv, preferences JSONL, participant quality): sessions
in id order, a batch at a time, and the log events that describe their questions."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import ParticipantSession, SessionEvent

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
