"""Queries of the study entry link: studies by key, sessions by recruitment id, the counts that
balance assignment and the quota, further access tokens, and idle sessions. Callers own the
transaction."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import delete, func, select, update
from sqlalchemy.orm import Session

from app.db.locking import for_writer
from app.db.models import ParticipantSession, SessionAccessToken, Study

# statuses of sessions that ended without finishing (they count only if the study says so)
INACTIVE_STATUSES = ("abandoned", "timed_out", "declined", "failed")
IDLE_STATUSES = ("created", "running")  # those that can time out


def study_by_entry_key(db: Session, key: str, *, lock: bool = False) -> Study | None:
    return db.scalar(for_writer(select(Study).where(Study.entry_key == key), lock))


def session_by_platform_id(db: Session, study_id: int, platform: str, platform_id: str) -> ParticipantSession | None:
    return db.scalar(
        select(ParticipantSession).where(
            ParticipantSession.study_id == study_id,
            ParticipantSession.platform == platform,
            ParticipantSession.platform_id == platform_id,
        )
    )


def counted_algorithm_counts(db: Session, study_id: int, count_inactive: bool) -> dict[str, int]:
    """{algorithm: the study's sessions that count}: all of them, or (``count_inactive`` False)
    those neither ended unfinished nor excluded."""
    query = select(ParticipantSession.algorithm, func.count()).where(
        ParticipantSession.study_id == study_id, ParticipantSession.preview.is_(False)
    )
    if not count_inactive:
        query = query.where(ParticipantSession.status.not_in(INACTIVE_STATUSES), ParticipantSession.excluded.is_(False))
    rows = db.execute(query.group_by(ParticipantSession.algorithm)).all()
    return {algorithm: number for algorithm, number in rows}


def sessions_of_algorithm(db: Session, study_id: int, algorithm: str) -> int:
    """How many sessions of the study run ``algorithm`` (whatever their status)."""
    return int(
        db.scalar(
            select(func.count())
            .select_from(ParticipantSession)
            .where(
                ParticipantSession.study_id == study_id,
                ParticipantSession.algorithm == algorithm,
                ParticipantSession.preview.is_(False),
            )
        )
        or 0
    )


def session_by_access_token(db: Session, token_hash: str, *, lock: bool = False) -> ParticipantSession | None:
    query = select(ParticipantSession).join(SessionAccessToken, SessionAccessToken.session_id == ParticipantSession.id)
    return db.scalar(for_writer(query.where(SessionAccessToken.token_hash == token_hash), lock))


def add_access_token(db: Session, session_id: int, token_hash: str, keep: int) -> None:
    """Add a further token of the session and drop its oldest beyond the newest ``keep``."""
    db.add(SessionAccessToken(session_id=session_id, token_hash=token_hash))
    db.flush()
    newest = (
        select(SessionAccessToken.id)
        .where(SessionAccessToken.session_id == session_id)
        .order_by(SessionAccessToken.id.desc())
        .limit(keep)
    )
    db.execute(
        delete(SessionAccessToken).where(
            SessionAccessToken.session_id == session_id, SessionAccessToken.id.not_in(newest.scalar_subquery())
        )
    )


def idle_candidates(db: Session, study_id: int | None) -> Sequence[tuple[int, datetime, int]]:
    """(id, last activity, idle limit s) of the sessions (of the study, or all) that could have
    timed out."""
    query = select(ParticipantSession.id, ParticipantSession.last_activity_at, ParticipantSession.idle_limit_s)
    if study_id is not None:
        query = query.where(ParticipantSession.study_id == study_id)
    rows = db.execute(
        query.where(
            ParticipantSession.status.in_(IDLE_STATUSES),
            ParticipantSession.idle_limit_s.is_not(None),
            ParticipantSession.last_activity_at.is_not(None),
        )
    ).all()
    return [(session_id, last, limit) for session_id, last, limit in rows if last is not None and limit is not None]


def mark_timed_out(db: Session, session_id: int, last_activity_at: datetime) -> bool:
    """Set the session timed_out if it is still idle as read (no answer came meanwhile)."""
    result = db.execute(
        update(ParticipantSession)
        .where(
            ParticipantSession.id == session_id,
            ParticipantSession.status.in_(IDLE_STATUSES),
            ParticipantSession.last_activity_at == last_activity_at,
        )
        .values(status="timed_out")
        .execution_options(synchronize_session=False)
    )
    return bool(result.rowcount)  # type: ignore[attr-defined]
