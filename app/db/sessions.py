"""Every query the app makes on participant sessions (and the study lookups they need). Callers
own the transaction (they pass an ORM session). ``lock=True`` is for a writer that checks the row
and then changes it (see ``app.db.locking``)."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime

from sqlalchemy import delete, func, insert, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.db import entry
from app.db.locking import for_writer
from app.db.models import ParticipantSession, SessionAnswer, SessionEvent, Study, utc_now


def get_or_create_study(
    db: Session, name: str, answer_check: str = "retry", description: str = "", language: str = "en"
) -> Study:
    """The study named ``name``, created if there is none (also when another transaction creates
    it at the same time: the unique name refuses the second insert, which then reads the first)."""
    study = db.scalar(select(Study).where(Study.name == name))
    if study is not None:
        return study
    try:
        with db.begin_nested():
            study = Study(name=name, answer_check=answer_check, description=description, language=language)
            db.add(study)
    except IntegrityError:
        study = db.scalars(select(Study).where(Study.name == name)).one()
    return study


def add_session(db: Session, participant_session: ParticipantSession) -> ParticipantSession:
    db.add(participant_session)
    db.flush()
    return participant_session


def session_by_token_hash(db: Session, token_hash: str, *, lock: bool = False) -> ParticipantSession | None:
    """The session of a token: its own, or one given when its recruitment id came back to the
    entry link (a second indexed lookup, only for tokens that are not a session's own)."""
    found = db.scalar(for_writer(select(ParticipantSession).where(ParticipantSession.token_hash == token_hash), lock))
    return found if found is not None else entry.session_by_access_token(db, token_hash, lock=lock)


def session_by_id(db: Session, session_id: int, *, lock: bool = False) -> ParticipantSession | None:
    return db.scalar(for_writer(select(ParticipantSession).where(ParticipantSession.id == session_id), lock))


def session_for_update(db: Session, session_id: int) -> ParticipantSession | None:
    """The session row read fresh and locked until the transaction ends, so that writers from
    other server processes queue here and then see what the first one stored (see
    ``app.db.locking``)."""
    return session_by_id(db, session_id, lock=True)


def sessions_of_study(db: Session, study_id: int, *, include_preview: bool = False) -> Sequence[ParticipantSession]:
    """The study's sessions, oldest first; the experimenter's preview sessions only if asked."""
    query = select(ParticipantSession).where(ParticipantSession.study_id == study_id)
    if not include_preview:
        query = query.where(ParticipantSession.preview.is_(False))
    return db.scalars(query.order_by(ParticipantSession.id)).all()


def study_by_id(db: Session, study_id: int, *, lock: bool = False) -> Study | None:
    return db.scalar(for_writer(select(Study).where(Study.id == study_id), lock))


def study_of(db: Session, participant_session: ParticipantSession) -> Study:
    """The session's study (by primary key: not read again while the transaction holds it)."""
    study = db.get(Study, participant_session.study_id)
    assert study is not None  # a session's study is never deleted before it
    return study


def answers_of(db: Session, session_id: int, start: int = 0, stop: int | None = None) -> Sequence[SessionAnswer]:
    """The session's answers in order; only those to questions ``start`` to ``stop - 1`` if given."""
    query = select(SessionAnswer).where(SessionAnswer.session_id == session_id, SessionAnswer.query_index >= start)
    if stop is not None:
        query = query.where(SessionAnswer.query_index < stop)
    return db.scalars(query.order_by(SessionAnswer.query_index)).all()


def answer_at(db: Session, session_id: int, query_index: int) -> SessionAnswer | None:
    return db.scalar(
        select(SessionAnswer).where(SessionAnswer.session_id == session_id, SessionAnswer.query_index == query_index)
    )


def add_answer(db: Session, answer: SessionAnswer) -> None:
    db.add(answer)


def append_events(
    db: Session, participant_session: ParticipantSession, events: Sequence[tuple[str, int | None, dict[str, object]]]
) -> None:
    """Append (event_type, query_index, payload) rows, numbering them after the existing ones.

    One bulk INSERT (rows, not objects): the log is written and not read back as objects in the
    same transaction, and the unit of work tracking each entry as an object cost about twice
    the CPU (several entries per answer)."""
    now, first = utc_now(), participant_session.events_count
    rows = [
        {
            "session_id": participant_session.id,
            "seq": first + offset,
            "event_type": event_type,
            "query_index": query_index,
            "payload": payload,
            "created_at": now,
        }
        for offset, (event_type, query_index, payload) in enumerate(events)
    ]
    if rows:
        # counted first: the INSERT's autoflush then writes the session row once, with the count
        participant_session.events_count = first + len(rows)
        db.execute(insert(SessionEvent), rows)


def delete_events(db: Session, participant_session: ParticipantSession) -> None:
    """Empty the session's log (a session re-planned before its first answer starts it again)."""
    db.execute(delete(SessionEvent).where(SessionEvent.session_id == participant_session.id))
    participant_session.events_count = 0


def events_of(db: Session, session_id: int, event_type: str | None = None) -> Sequence[SessionEvent]:
    query = select(SessionEvent).where(SessionEvent.session_id == session_id)
    if event_type is not None:
        query = query.where(SessionEvent.event_type == event_type)
    return db.scalars(query.order_by(SessionEvent.seq)).all()


def touch(participant_session: ParticipantSession, when: datetime | None = None) -> None:
    participant_session.last_activity_at = when or utc_now()


def refusals_at(db: Session, session_id: int, query_index: int) -> int:
    """How many refused answers to question ``query_index`` the session's log holds."""
    return int(
        db.scalar(
            select(func.count())
            .select_from(SessionEvent)
            .where(
                SessionEvent.session_id == session_id,
                SessionEvent.query_index == query_index,
                SessionEvent.event_type == "answer_refused",
            )
        )
        or 0
    )


def refusal_cap(db: Session, study_id: int) -> int:
    """The study's cap on logged refusals per question (``Study.max_refusals_per_question``)."""
    return int(db.scalar(select(Study.max_refusals_per_question).where(Study.id == study_id)) or 0)
