"""Queries of the study entry link: studies by key, sessions by recruitment id, the counts that
balance assignment and the quota, further access tokens, and idle sessions. Callers own the
transaction."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import and_, delete, exists, func, not_, select, update
from sqlalchemy.orm import Session
from sqlalchemy.sql.elements import ColumnElement

from app.db.locking import for_writer
from app.db.models import EntryCreation, PageVisit, ParticipantSession, PracticeAnswer, SessionAccessToken, Study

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


def counted_algorithm_counts(
    db: Session, study_id: int, count_inactive: bool, not_started_before: datetime | None = None
) -> dict[str, int]:
    """{algorithm: the study's sessions that count}: all of them, or (``count_inactive`` False)
    those neither ended unfinished nor excluded; with ``not_started_before``, less those made
    before it that have not started (``not_started``). Preview sessions never count."""
    query = select(ParticipantSession.algorithm, func.count()).where(
        ParticipantSession.study_id == study_id, ParticipantSession.preview.is_(False)
    )
    if not count_inactive:
        query = query.where(ParticipantSession.status.not_in(INACTIVE_STATUSES), ParticipantSession.excluded.is_(False))
    if not_started_before is not None:
        query = query.where(not_(and_(ParticipantSession.created_at < not_started_before, not_started())))
    rows = db.execute(query.group_by(ParticipantSession.algorithm)).all()
    return {algorithm: number for algorithm, number in rows}


def not_started() -> ColumnElement[bool]:
    """A session that has neither an answer nor a protocol step: no consent choice, no page
    left, no practice attempt (an arrival that was never used)."""
    return and_(
        ParticipantSession.status.in_(IDLE_STATUSES),
        ParticipantSession.answers_count == 0,
        ParticipantSession.consent_choice.is_(None),
        ~exists().where(PageVisit.session_id == ParticipantSession.id, PageVisit.left_at.is_not(None)),
        ~exists().where(PracticeAnswer.session_id == ParticipantSession.id),
    )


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


def add_access_token(db: Session, session_id: int, token_hash: str) -> None:
    """Add a further token of the session (the earlier ones stay valid: an open tab keeps working)."""
    db.add(SessionAccessToken(session_id=session_id, token_hash=token_hash))
    db.flush()


def access_tokens_of(db: Session, session_id: int) -> int:
    """How many further tokens the session has."""
    return int(
        db.scalar(
            select(func.count()).select_from(SessionAccessToken).where(SessionAccessToken.session_id == session_id)
        )
        or 0
    )


def creations_since(db: Session, study_id: int, client_hash: str, since: datetime) -> int:
    """How many sessions the client made at the study's entry link since ``since``."""
    return int(
        db.scalar(
            select(func.count())
            .select_from(EntryCreation)
            .where(
                EntryCreation.study_id == study_id,
                EntryCreation.client_hash == client_hash,
                EntryCreation.created_at >= since,
            )
        )
        or 0
    )


def oldest_creation_since(db: Session, study_id: int, client_hash: str, since: datetime) -> datetime | None:
    return db.scalar(
        select(func.min(EntryCreation.created_at)).where(
            EntryCreation.study_id == study_id,
            EntryCreation.client_hash == client_hash,
            EntryCreation.created_at >= since,
        )
    )


def add_creation(db: Session, study_id: int, client_hash: str, at: datetime) -> None:
    """Count a new session of the client at the study's entry link."""
    db.add(EntryCreation(study_id=study_id, client_hash=client_hash, created_at=at))


def prune_creations(db: Session, study_id: int, before: datetime) -> None:
    """Drop the study's creation rows older than ``before`` (outside every window)."""
    db.execute(delete(EntryCreation).where(EntryCreation.study_id == study_id, EntryCreation.created_at < before))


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
