"""Idle sessions: a created or running session without an answer for longer than its idle limit
becomes ``timed_out`` (its answers stay; it takes no more).

No background thread: the status is brought up to date whenever a session is read (its state, an
answer, the monitor, the export, the entry link), by a conditional UPDATE that only changes a row
still idle as read, so that an answer stored meanwhile by another server process wins. Reading a
session that is not past its limit costs nothing: the limit is stored with the session
(``idle_limit_s``, the study's limit when it was made) and compared with the row already read.
Only sessions that have been active (``last_activity_at`` set: an answer, or an arrival at the
entry link) can time out, so a per-session link not yet opened never does.
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta

from sqlalchemy.orm import Session, sessionmaker

from app.db import entry as db_entry
from app.db.models import ParticipantSession, utc_now
from app.form_numbers import whole_number
from app.services.participant.transactions import transaction

DEFAULT_IDLE_LIMIT_MIN = 30
IDLE_LIMIT_MIN = (1, 1440)


def parse_idle_limit(value: str) -> int:
    """Minutes without an answer before a session times out: 1 to 1440 (empty: 30)."""
    low, high = IDLE_LIMIT_MIN
    try:
        minutes = whole_number(value.strip() or str(DEFAULT_IDLE_LIMIT_MIN))
    except ValueError:
        raise ValueError(f"the inactivity limit is a whole number of minutes from {low} to {high}") from None
    if not low <= minutes <= high:
        raise ValueError(f"the inactivity limit is a whole number of minutes from {low} to {high}")
    return minutes


def past_limit(last_activity_at: datetime | None, limit_s: int | None, now: datetime) -> bool:
    if last_activity_at is None or limit_s is None:
        return False
    last = last_activity_at if last_activity_at.tzinfo else last_activity_at.replace(tzinfo=UTC)  # SQLite: naive UTC
    return now - last > timedelta(seconds=limit_s)


def expire_if_idle(factory: sessionmaker[Session], participant_session: ParticipantSession) -> bool:
    """Time the (detached) session out if it is past its limit; returns whether it did."""
    if participant_session.status not in db_entry.IDLE_STATUSES:
        return False
    last = participant_session.last_activity_at
    if not past_limit(last, participant_session.idle_limit_s, utc_now()):
        return False
    assert last is not None
    with transaction(factory) as db:
        changed = db_entry.mark_timed_out(db, participant_session.id, last)
    if changed:  # else another writer came first (an answer, or another process timing it out)
        participant_session.status = "timed_out"
    return changed


def expire_idle_sessions(db: Session, study_id: int | None, now: datetime | None = None) -> int:
    """Time out every session of the study (None: of every study) past its limit, in the
    caller's transaction."""
    now = now or utc_now()
    expired = 0
    for session_id, last, limit_s in db_entry.idle_candidates(db, study_id):
        if past_limit(last, limit_s, now) and db_entry.mark_timed_out(db, session_id, last):
            expired += 1
    return expired


def expire_idle_of_study(factory: sessionmaker[Session], study_id: int | None) -> int:
    """``expire_idle_sessions`` in a transaction of its own (the monitor, the export)."""
    with transaction(factory) as db:
        return expire_idle_sessions(db, study_id)


def closed_message(participant_session: ParticipantSession) -> str:
    """Why a closed session takes no more answers, in one line."""
    if participant_session.status == "timed_out":
        minutes = (participant_session.idle_limit_s or 0) // 60
        return f"this session timed out after {minutes} minutes without an answer; it takes no more answers"
    return f"this session is {participant_session.status}; it takes no more answers"
