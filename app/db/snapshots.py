"""Queries of the agents' snapshots (``AgentSnapshot``): one row per session, the latest. Callers
own the transaction."""

from __future__ import annotations

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from app.db.models import AgentSnapshot, utc_now


def latest_snapshot(db: Session, session_id: int, app_version: str, max_answers: int) -> AgentSnapshot | None:
    """The session's snapshot if it was taken by ``app_version`` after at most ``max_answers`` answers."""
    return db.scalar(
        select(AgentSnapshot).where(
            AgentSnapshot.session_id == session_id,
            AgentSnapshot.app_version == app_version,
            AgentSnapshot.answers_count <= max_answers,
        )
    )


def snapshot_answers(db: Session, session_id: int) -> int | None:
    """After how many answers the session's stored snapshot was taken (None: it has none)."""
    return db.scalar(select(AgentSnapshot.answers_count).where(AgentSnapshot.session_id == session_id))


def replace_snapshot(db: Session, session_id: int, answers_count: int, app_version: str, data: bytes) -> None:
    """The session's snapshot becomes this one (the older one goes)."""
    delete_snapshot(db, session_id)
    db.add(
        AgentSnapshot(
            session_id=session_id, answers_count=answers_count, app_version=app_version, data=data, created_at=utc_now()
        )
    )


def delete_snapshot(db: Session, session_id: int) -> None:
    db.execute(delete(AgentSnapshot).where(AgentSnapshot.session_id == session_id))
