"""SQL for dashboard logins kept on the server (``DashboardSession`` rows). Callers own the
transaction."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import delete, or_, select
from sqlalchemy.orm import Session

from app.db.models import DashboardSession, Experimenter


def add_session(db: Session, id_hash: str, experimenter_id: int, now: datetime) -> None:
    db.add(DashboardSession(id_hash=id_hash, experimenter_id=experimenter_id, created_at=now, last_seen_at=now))
    db.flush()


def session_with_account(db: Session, id_hash: str) -> tuple[DashboardSession, Experimenter] | None:
    """The login whose id hashes to ``id_hash`` and its account, if both exist."""
    row = db.execute(
        select(DashboardSession, Experimenter)
        .join(Experimenter, Experimenter.id == DashboardSession.experimenter_id)
        .where(DashboardSession.id_hash == id_hash)
    ).one_or_none()
    return None if row is None else (row[0], row[1])


def delete_session(db: Session, id_hash: str) -> None:
    db.execute(delete(DashboardSession).where(DashboardSession.id_hash == id_hash))


def delete_sessions_of(db: Session, experimenter_id: int) -> int:
    """End every login of the account; returns how many there were."""
    result = db.execute(delete(DashboardSession).where(DashboardSession.experimenter_id == experimenter_id))
    return int(getattr(result, "rowcount", 0) or 0)


def delete_expired(db: Session, idle_before: datetime, created_before: datetime) -> None:
    db.execute(
        delete(DashboardSession).where(
            or_(DashboardSession.last_seen_at < idle_before, DashboardSession.created_at < created_before)
        )
    )


def sessions_of(db: Session, experimenter_id: int) -> list[DashboardSession]:
    return list(
        db.scalars(
            select(DashboardSession)
            .where(DashboardSession.experimenter_id == experimenter_id)
            .order_by(DashboardSession.created_at)
        )
    )
