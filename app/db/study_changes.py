"""SQL of a study's edits: whether it has a participant's answer (it is launched), its change
log, and the experimenter's preview sessions."""

from __future__ import annotations

from collections.abc import Sequence

from sqlalchemy import exists, or_, select
from sqlalchemy.orm import Session

from app.db.models import ParticipantSession, PracticeAnswer, QuestionnaireAnswer, Study, StudyChange


def has_participant_answer(db: Session, study_id: int) -> bool:
    """Whether a session of the study that is not a preview has any answer: to the agent
    (accepted or refused), to the practice, to the consent page or to the questionnaire."""
    of_study = (ParticipantSession.study_id == study_id, ParticipantSession.preview.is_(False))
    answered = select(ParticipantSession.id).where(
        *of_study,
        or_(
            ParticipantSession.answers_count > 0,
            ParticipantSession.misses > 0,
            ParticipantSession.consent_choice.is_not(None),
            ParticipantSession.questionnaire_at.is_not(None),
        ),
    )
    practised = (
        select(PracticeAnswer.id)
        .join(ParticipantSession, ParticipantSession.id == PracticeAnswer.session_id)
        .where(*of_study)
    )
    questioned = (
        select(QuestionnaireAnswer.id)
        .join(ParticipantSession, ParticipantSession.id == QuestionnaireAnswer.session_id)
        .where(*of_study)
    )
    return bool(db.scalar(select(exists(answered) | exists(practised) | exists(questioned))))


def name_taken(db: Session, name: str, other_than: int) -> bool:
    return db.scalar(select(Study.id).where(Study.name == name, Study.id != other_than)) is not None


def add_change(db: Session, change: StudyChange) -> None:
    db.add(change)


def changes_of_study(db: Session, study_id: int) -> Sequence[StudyChange]:
    return db.scalars(select(StudyChange).where(StudyChange.study_id == study_id).order_by(StudyChange.id)).all()


def preview_sessions(db: Session, study_id: int) -> Sequence[ParticipantSession]:
    return db.scalars(
        select(ParticipantSession)
        .where(ParticipantSession.study_id == study_id, ParticipantSession.preview.is_(True))
        .order_by(ParticipantSession.id)
    ).all()


def delete_preview_sessions(db: Session, study_id: int, session_id: int | None = None) -> int:
    """Delete the study's preview sessions (or the one ``session_id``) with everything they hold
    (the foreign keys cascade); participants' sessions are never touched. Returns how many."""
    rows = [s for s in preview_sessions(db, study_id) if session_id is None or s.id == session_id]
    for row in rows:
        db.delete(row)
    return len(rows)
