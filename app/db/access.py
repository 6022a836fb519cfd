"""SQL for who may see which study: owners and share lists. Callers own the transaction."""

from __future__ import annotations

from sqlalchemy import delete, or_, select
from sqlalchemy.orm import Session

from app.db.models import Experimenter, ParticipantSession, Study, StudyShare


def owner_and_shared(db: Session, study_id: int, experimenter_id: int) -> tuple[bool, bool] | None:
    """(owned by the account, shared with it) for an existing study, None if there is none."""
    owner = db.execute(select(Study.owner_id).where(Study.id == study_id)).one_or_none()
    if owner is None:
        return None
    shared = db.scalar(
        select(StudyShare.study_id).where(
            StudyShare.study_id == study_id, StudyShare.experimenter_id == experimenter_id
        )
    )
    return owner[0] == experimenter_id, shared is not None


def visible_study_ids(db: Session, experimenter_id: int) -> set[int]:
    """The studies the account owns or that are shared with it."""
    shared = select(StudyShare.study_id).where(StudyShare.experimenter_id == experimenter_id)
    return set(db.scalars(select(Study.id).where(or_(Study.owner_id == experimenter_id, Study.id.in_(shared)))))


def study_of_session(db: Session, session_id: int) -> int | None:
    return db.scalar(select(ParticipantSession.study_id).where(ParticipantSession.id == session_id))


def add_share(db: Session, study_id: int, experimenter_id: int) -> None:
    if db.get(StudyShare, (study_id, experimenter_id)) is None:
        db.add(StudyShare(study_id=study_id, experimenter_id=experimenter_id))
        db.flush()


def remove_share(db: Session, study_id: int, experimenter_id: int) -> None:
    db.execute(delete(StudyShare).where(StudyShare.study_id == study_id, StudyShare.experimenter_id == experimenter_id))


def shared_names(db: Session, study_id: int) -> list[str]:
    return list(
        db.scalars(
            select(Experimenter.username)
            .join(StudyShare, StudyShare.experimenter_id == Experimenter.id)
            .where(StudyShare.study_id == study_id)
            .order_by(Experimenter.username)
        )
    )
