"""Queries on the protocol's rows: page visits, practice answers and questionnaire answers of
participant sessions (app.services.participant.protocol). Callers own the transaction."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.db.models import PageVisit, ParticipantSession, PracticeAnswer, QuestionnaireAnswer


def visits_of(db: Session, session_id: int) -> Sequence[PageVisit]:
    return db.scalars(select(PageVisit).where(PageVisit.session_id == session_id).order_by(PageVisit.id)).all()


def visit(db: Session, session_id: int, page: str) -> PageVisit | None:
    return db.scalar(select(PageVisit).where(PageVisit.session_id == session_id, PageVisit.page == page))


def add(db: Session, row: PageVisit | PracticeAnswer | QuestionnaireAnswer) -> None:
    db.add(row)
    db.flush()


def practice_attempts(db: Session, session_id: int, question: int) -> int:
    """How many attempts at practice question ``question`` the session has stored."""
    return int(
        db.scalar(
            select(func.count())
            .select_from(PracticeAnswer)
            .where(PracticeAnswer.session_id == session_id, PracticeAnswer.question == question)
        )
        or 0
    )


def practice_of(db: Session, session_ids: Sequence[int]) -> Sequence[PracticeAnswer]:
    return db.scalars(
        select(PracticeAnswer)
        .where(PracticeAnswer.session_id.in_(session_ids))
        .order_by(PracticeAnswer.session_id, PracticeAnswer.question, PracticeAnswer.attempt)
    ).all()


def questionnaire_of(db: Session, session_id: int) -> Sequence[QuestionnaireAnswer]:
    return db.scalars(
        select(QuestionnaireAnswer).where(QuestionnaireAnswer.session_id == session_id).order_by(QuestionnaireAnswer.id)
    ).all()


def visits_by_session(db: Session, session_ids: Sequence[int]) -> Sequence[PageVisit]:
    return db.scalars(
        select(PageVisit).where(PageVisit.session_id.in_(session_ids)).order_by(PageVisit.session_id, PageVisit.id)
    ).all()


def practice_counts(db: Session, session_ids: Sequence[int]) -> dict[int, tuple[int, int]]:
    """{session id: (attempts, wrong attempts)} of the practice round."""
    rows = db.execute(
        select(PracticeAnswer.session_id, PracticeAnswer.correct, func.count())
        .where(PracticeAnswer.session_id.in_(session_ids))
        .group_by(PracticeAnswer.session_id, PracticeAnswer.correct)
    ).all()
    counts: dict[int, tuple[int, int]] = {}
    for session_id, correct, number in rows:
        attempts, wrong = counts.get(session_id, (0, 0))
        counts[session_id] = (attempts + number, wrong + (0 if correct else number))
    return counts


def questionnaire_rows(
    db: Session, study_id: int | None, after: int, limit: int
) -> Sequence[tuple[QuestionnaireAnswer, ParticipantSession]]:
    """Questionnaire answers (of one study, or all) with their session, in id order after ``after``."""
    query = (
        select(QuestionnaireAnswer, ParticipantSession)
        .join(ParticipantSession, ParticipantSession.id == QuestionnaireAnswer.session_id)
        .where(QuestionnaireAnswer.id > after)
        .order_by(QuestionnaireAnswer.id)
        .limit(limit)
    )
    if study_id is not None:
        query = query.where(ParticipantSession.study_id == study_id)
    query = query.where(ParticipantSession.preview.is_(False))  # the experimenter's previews are not data
    return [(answer, session) for answer, session in db.execute(query).all()]


def tlx_answers(db: Session, session_ids: Sequence[int]) -> Sequence[QuestionnaireAnswer]:
    """The NASA-TLX answers of the sessions."""
    return db.scalars(
        select(QuestionnaireAnswer).where(
            QuestionnaireAnswer.session_id.in_(session_ids), QuestionnaireAnswer.item_type == "tlx"
        )
    ).all()


def study_numeric_answers(db: Session, study_id: int) -> list[tuple[int, str, str, float]]:
    """(session id, algorithm, item id, value) of the numeric questionnaire answers of the
    study's sessions that are not excluded."""
    rows = db.execute(
        select(
            QuestionnaireAnswer.session_id,
            ParticipantSession.algorithm,
            QuestionnaireAnswer.item_id,
            QuestionnaireAnswer.value_number,
        )
        .join(ParticipantSession, ParticipantSession.id == QuestionnaireAnswer.session_id)
        .where(
            ParticipantSession.study_id == study_id,
            ParticipantSession.excluded.is_(False),
            ParticipantSession.preview.is_(False),
            QuestionnaireAnswer.value_number.is_not(None),
        )
        .order_by(QuestionnaireAnswer.id)
    ).all()
    return [(session_id, algorithm, item_id, float(value or 0)) for session_id, algorithm, item_id, value in rows]
