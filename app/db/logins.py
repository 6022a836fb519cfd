"""SQL for the login rate limit: recent failed logins per (hashed) key, shared by every server
process."""

from __future__ import annotations

from collections.abc import Collection, Sequence
from datetime import datetime

from sqlalchemy import delete, func, select, text
from sqlalchemy.orm import Session

from app.db.models import LoginFailure

# Any fixed 64-bit number: the PostgreSQL advisory lock that orders login bookkeeping.
LOGIN_LOCK_KEY = 0x4A50414C4C4F47  # "JPALLOG"


def lock_login_bookkeeping(db: Session) -> None:
    """Make concurrent login attempts (in any server process) count one after another until this
    transaction ends. SQLite's ``BEGIN IMMEDIATE`` already does; PostgreSQL takes an advisory
    transaction lock, as its default isolation would let two attempts count the same rows."""
    if db.get_bind().dialect.name == "postgresql":
        db.execute(text("SELECT pg_advisory_xact_lock(:key)"), {"key": LOGIN_LOCK_KEY})


def prune_failures(db: Session, before: datetime) -> None:
    """Forget failures at or before ``before`` (they no longer count)."""
    db.execute(delete(LoginFailure).where(LoginFailure.failed_at <= before))


def newest_failures(db: Session, key_hash: str, since: datetime, limit: int) -> Sequence[datetime]:
    """The times of the key's newest ``limit`` failures after ``since``, newest first."""
    return db.scalars(
        select(LoginFailure.failed_at)
        .where(LoginFailure.key_hash == key_hash, LoginFailure.failed_at > since)
        .order_by(LoginFailure.failed_at.desc())
        .limit(limit)
    ).all()


def add_failures(db: Session, key_hashes: Collection[str], when: datetime) -> list[int]:
    """One failure per key at ``when``; returns the new rows' ids."""
    rows = [LoginFailure(key_hash=key_hash, failed_at=when) for key_hash in key_hashes]
    db.add_all(rows)
    db.flush()
    return [row.id for row in rows]


def delete_failures(db: Session, ids: Collection[int]) -> None:
    db.execute(delete(LoginFailure).where(LoginFailure.id.in_(ids)))


def count_failures(db: Session, key_hash: str, since: datetime) -> int:
    """How many failures the key has after ``since``."""
    return int(
        db.scalar(
            select(func.count())
            .select_from(LoginFailure)
            .where(LoginFailure.key_hash == key_hash, LoginFailure.failed_at > since)
        )
        or 0
    )
