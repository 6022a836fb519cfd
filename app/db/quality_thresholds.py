"""SQL of the participant-quality thresholds stored per study (app.services.data.quality)."""

from __future__ import annotations

from collections.abc import Collection

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import StudyQualityThresholds, utc_now

FIELDS = ("fast_ms", "pause_ms", "min_agreement", "max_fast_share")


def stored_thresholds(db: Session, study_ids: Collection[int] | None = None) -> dict[int, dict[str, float]]:
    """study id -> its stored thresholds (of ``study_ids``, or of every study with a row)."""
    query = select(StudyQualityThresholds)
    if study_ids is not None:
        query = query.where(StudyQualityThresholds.study_id.in_(list(study_ids)))
    return {row.study_id: {name: getattr(row, name) for name in FIELDS} for row in db.scalars(query)}


def store_thresholds(db: Session, study_id: int, values: dict[str, float]) -> None:
    """Insert or replace the study's row (in the caller's transaction)."""
    row = db.get(StudyQualityThresholds, study_id, with_for_update=True)
    if row is None:
        row = StudyQualityThresholds(study_id=study_id)
        db.add(row)
    for name in FIELDS:
        setattr(row, name, values[name])
    row.updated_at = utc_now()
