"""Queries on experimenter accounts. Callers own the transaction (they pass an ORM session)."""

from __future__ import annotations

from sqlalchemy import exists, select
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


def has_accounts(db: Session) -> bool:
    return bool(db.scalar(select(exists().where(Experimenter.id.is_not(None)))))


def all_experimenters(db: Session) -> list[Experimenter]:
    return list(db.scalars(select(Experimenter).order_by(Experimenter.username)))
