"""Counts for the metrics endpoint."""

from __future__ import annotations

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.db.models import ParticipantSession


def running_sessions(db: Session) -> int:
    """Participant sessions that have an answer and are not closed."""
    query = select(func.count()).select_from(ParticipantSession).where(ParticipantSession.status == "running")
    return int(db.scalar(query) or 0)
