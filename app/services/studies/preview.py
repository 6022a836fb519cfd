"""The experimenter's "Preview as participant": a session of the study's current settings, made
as a participant's would be but marked ``preview``.

A preview session is not counted for the quota or the balance of algorithms (nor for the seed
list's order), is left out of the monitor, the exports and the analysis, never makes the study
launched (app.services.studies.edit), and can be deleted with everything it holds. The entry link's
state and quota do not stop one: the experimenter may preview a paused or full study.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from sqlalchemy.orm import Session, sessionmaker

from app.db import sessions as stored_sessions
from app.db import study_changes as db_changes
from app.errors import Invalid, StudyNotFound
from app.services.participant import new_session
from app.services.studies.sessions import session_plan


@dataclass(frozen=True)
class PreviewSession:
    """A preview session as the study page lists it."""

    id: int
    algorithm: str
    status: str
    answers: int
    created_at: datetime


def create_preview(factory: sessionmaker[Session], study_id: int, algorithm: str | None = None) -> str:
    """Make a preview session of ``algorithm`` (one of the study's; default its first) and return
    its token (the participant page is ``/s/{token}``; only its hash is stored)."""
    with factory() as db, db.begin():
        study = stored_sessions.study_by_id(db, study_id)
        if study is None:
            raise StudyNotFound(f"no study has id {study_id}")
        chosen = algorithm or study.algorithms[0]
        if chosen not in study.algorithms:
            raise Invalid(f"the study runs {', '.join(study.algorithms)}, not {chosen[:16]!r}")
        created = new_session(db, study, session_plan(db, study, chosen))
        created.row.preview = True
        created.row.label = "preview"
        return created.token


def previews_of(factory: sessionmaker[Session], study_id: int) -> list[PreviewSession]:
    with factory() as db:
        return [
            PreviewSession(s.id, s.algorithm, s.status, s.answers_count, s.created_at)
            for s in db_changes.preview_sessions(db, study_id)
        ]


def delete_previews(factory: sessionmaker[Session], study_id: int, session_id: int | None = None) -> int:
    """Delete the study's preview sessions (or one of them); returns how many were deleted."""
    with factory() as db, db.begin():
        return db_changes.delete_preview_sessions(db, study_id, session_id)
