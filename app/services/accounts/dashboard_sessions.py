"""Dashboard logins kept on the server: the signed cookie carries only a random session id, and
the login lives as long as its stored row. A row ends by logout, by a password change, by
disabling the account, by ``jpal admin sessions USER --revoke``, after ``IDLE_TIMEOUT`` without
use or ``ABSOLUTE_TIMEOUT`` after login, whichever comes first; being in the database, the end
holds in every server process and across restarts.
"""

from __future__ import annotations

import hashlib
import secrets
from datetime import UTC, datetime, timedelta

from sqlalchemy.orm import Session, sessionmaker

from app.db import accounts as account_queries
from app.db import dashboard_sessions as queries
from app.db.models import Experimenter, utc_now

IDLE_TIMEOUT = timedelta(hours=2)
ABSOLUTE_TIMEOUT = timedelta(hours=12)
# A use is written back at most this often (not on every request: that would be a write per page).
TOUCH_EVERY = timedelta(minutes=1)


def _hash(session_id: str) -> str:
    return hashlib.sha256(session_id.encode("utf-8")).hexdigest()


def _aware(moment: datetime) -> datetime:
    """SQLite gives back naive datetimes; they are UTC."""
    return moment if moment.tzinfo is not None else moment.replace(tzinfo=UTC)


def start(factory: sessionmaker[Session], experimenter_id: int) -> str:
    """A new login of the account; returns the session id for the cookie (only its hash is kept)."""
    session_id = secrets.token_urlsafe(32)
    now = utc_now()
    with factory() as db, db.begin():
        queries.delete_expired(db, now - IDLE_TIMEOUT, now - ABSOLUTE_TIMEOUT)
        queries.add_session(db, _hash(session_id), experimenter_id, now)
    return session_id


def resolve(factory: sessionmaker[Session], session_id: str) -> Experimenter | None:
    """The account of a live login (touched), or None: unknown, ended, expired or disabled."""
    now = utc_now()
    with factory() as db, db.begin():
        found = queries.session_with_account(db, _hash(session_id))
        if found is None:
            return None
        row, experimenter = found
        last_seen, created = _aware(row.last_seen_at), _aware(row.created_at)
        if experimenter.disabled_at is not None or now - last_seen > IDLE_TIMEOUT or now - created > ABSOLUTE_TIMEOUT:
            db.delete(row)
            return None
        if now - last_seen >= TOUCH_EVERY:
            row.last_seen_at = now
        db.flush()
        db.expunge(experimenter)
        return experimenter


def end(factory: sessionmaker[Session], session_id: str) -> None:
    """Log out: the session id no longer opens anything."""
    with factory() as db, db.begin():
        queries.delete_session(db, _hash(session_id))


def revoke_all(factory: sessionmaker[Session], username: str) -> int:
    """End every login of ``username``; returns how many ended. An unknown name raises LookupError."""
    with factory() as db, db.begin():
        experimenter = account_queries.experimenter_by_username(db, username)
        if experimenter is None:
            raise LookupError(f"no account named {username!r}")
        return queries.delete_sessions_of(db, experimenter.id)


def active_sessions(factory: sessionmaker[Session], username: str) -> list[tuple[datetime, datetime]]:
    """(logged in at, last used at) of each live login of ``username``."""
    now = utc_now()
    with factory() as db:
        experimenter = account_queries.experimenter_by_username(db, username)
        if experimenter is None:
            raise LookupError(f"no account named {username!r}")
        rows = queries.sessions_of(db, experimenter.id)
        pairs = [(_aware(row.created_at), _aware(row.last_seen_at)) for row in rows]
    return [
        (created, seen) for created, seen in pairs if now - seen <= IDLE_TIMEOUT and now - created <= ABSOLUTE_TIMEOUT
    ]
