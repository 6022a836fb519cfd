"""Queries on experimenter accounts. Callers own the transaction (they pass an ORM session)."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import Experimenter


def experimenter_by_username(db: Session, username: str) -> Experimenter | None:
    """The account named ``username`` (exact match), if any."""
    return db.scalar(select(Experimenter).where(Experimenter.username == username))


def add_experimenter(db: Session, experimenter: Experimenter) -> Experimenter:
    """Insert ``experimenter`` and assign its id."""
    db.add(experimenter)
    db.flush()
    return experimenter


def experimenter_by_id(db: Session, experimenter_id: int) -> Experimenter | None:
    """The account with this id, if any."""
    return db.get(Experimenter, experimenter_id)
