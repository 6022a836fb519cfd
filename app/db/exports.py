"""The queries of the CSV export and the replay: batches of rows in key order (keyset pagination).

Each batch is read in its own short transaction by the caller, so a long download never holds a
database lock between batches (SQLite transactions here start with BEGIN IMMEDIATE).
"""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import Row, and_, select, tuple_
from sqlalchemy.orm import Session, aliased

from app.db.models import ParticipantSession, SessionAnswer, SessionEvent, Study


def session_batch(
    db: Session, study_id: int | None, after_id: int, limit: int, include_preview: bool = False
) -> Sequence[Row[ParticipantSession, str, SessionEvent | None]]:
    """Up to ``limit`` sessions with id > ``after_id`` (of one study, or all), in id order, each
    with its study's name and its "finished" event (None while unfinished); the experimenter's
    preview sessions only if asked."""
    finished = aliased(SessionEvent)
    query = (
        select(ParticipantSession, Study.name, finished)
        .join(Study, Study.id == ParticipantSession.study_id)
        .outerjoin(finished, and_(finished.session_id == ParticipantSession.id, finished.event_type == "finished"))
        .where(ParticipantSession.id > after_id)
        .order_by(ParticipantSession.id)
        .limit(limit)
    )
    if study_id is not None:
        query = query.where(ParticipantSession.study_id == study_id)
    if not include_preview:
        query = query.where(ParticipantSession.preview.is_(False))
    return db.execute(query).all()


def response_times(db: Session, session_ids: Sequence[int]) -> Sequence[Row[int, str, int]]:
    """(session id, kind, response_ms) of every stored answer of the sessions ``session_ids``."""
    query = (
        select(SessionAnswer.session_id, SessionAnswer.kind, SessionAnswer.response_ms)
        .where(SessionAnswer.session_id.in_(session_ids))
        .order_by(SessionAnswer.session_id, SessionAnswer.query_index)
    )
    return db.execute(query).all()


def event_batch(
    db: Session, study_id: int | None, after: tuple[int, int], limit: int, include_preview: bool = False
) -> Sequence[SessionEvent]:
    """Up to ``limit`` events after (session id, seq) ``after``, in (session id, seq) order
    (of preview sessions only if asked)."""
    session_id, seq = after
    query = select(SessionEvent).where(tuple_(SessionEvent.session_id, SessionEvent.seq) > tuple_(session_id, seq))
    # a correlated EXISTS keeps the (session_id, seq) index order: no sort per batch
    of_session = select(ParticipantSession.id).where(ParticipantSession.id == SessionEvent.session_id)
    if study_id is not None:
        of_session = of_session.where(ParticipantSession.study_id == study_id)
    if not include_preview:
        of_session = of_session.where(ParticipantSession.preview.is_(False))
    if study_id is not None or not include_preview:
        query = query.where(of_session.exists())
    return db.scalars(query.order_by(SessionEvent.session_id, SessionEvent.seq).limit(limit)).all()


def study_name(db: Session, study_id: int) -> str | None:
    return db.scalar(select(Study.name).where(Study.id == study_id))
