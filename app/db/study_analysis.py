"""SQL for the analysis of a study: the answers and events of its sessions that are not excluded
by the experimenter (its sessions themselves: ``app.db.sessions.sessions_of_study``)."""

from __future__ import annotations

from collections.abc import Collection, Sequence

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import ParticipantSession, SessionAnswer, SessionEvent


def answers_of_study(db: Session, study_id: int) -> Sequence[SessionAnswer]:
    """Accepted answers of the study's sessions that are not excluded."""
    return db.scalars(
        select(SessionAnswer)
        .join(ParticipantSession, SessionAnswer.session_id == ParticipantSession.id)
        .where(
            ParticipantSession.study_id == study_id,
            ParticipantSession.excluded.is_(False),
            ParticipantSession.preview.is_(False),
        )
        .order_by(SessionAnswer.session_id, SessionAnswer.query_index)
    ).all()


def events_of_study(db: Session, study_id: int, event_types: Collection[str]) -> Sequence[SessionEvent]:
    """Events of the given types of the study's sessions that are not excluded, in log order."""
    return db.scalars(
        select(SessionEvent)
        .join(ParticipantSession, SessionEvent.session_id == ParticipantSession.id)
        .where(
            ParticipantSession.study_id == study_id,
            ParticipantSession.excluded.is_(False),
            ParticipantSession.preview.is_(False),
            SessionEvent.event_type.in_(event_types),
        )
        .order_by(SessionEvent.session_id, SessionEvent.seq)
    ).all()
