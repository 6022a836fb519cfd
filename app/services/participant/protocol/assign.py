"""Giving a study created from the CLI (``jpal link --study NAME --protocol FILE``) its protocol."""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.db import sessions as stored_sessions
from app.db import studies as db_studies
from app.errors import Conflict
from app.languages import SOURCE_LANGUAGE


class ProtocolChange(Conflict):
    """The study already has sessions with another protocol."""


def give_protocol(
    factory: sessionmaker[Session], study_name: str, protocol: dict[str, Any] | None, language: str | None = None
) -> None:
    """Create the study if it is new and set its protocol; a study that has sessions keeps the one
    it has (changing it would change the pages of sessions already under way) unless it is the same."""
    with factory() as db, db.begin():
        study = stored_sessions.get_or_create_study(db, study_name, language=language or SOURCE_LANGUAGE)
        db_studies.lock_study(db, study)
        if (study.protocol or None) == (protocol or None):
            return
        if db_studies.algorithm_counts(db, study.id):
            raise ProtocolChange(f"the study {study_name!r} already has sessions with another protocol")
        study.protocol = protocol
