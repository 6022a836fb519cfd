"""What `jpal export` writes: the CSV directory, the bundle zip and/or the preferences JSONL."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from sqlalchemy.orm import Session, sessionmaker

from app.services import bundle, export, preferences


def run_export(
    factory: sessionmaker[Session],
    study_id: int | None,
    out: Path | None,
    bundle_path: Path | None,
    preferences_path: Path | None,
) -> Iterator[tuple[Path, int]]:
    """Write what is asked for; (path, data rows) of each file written."""
    if study_id is not None:
        export.study_label(factory, study_id)  # UnknownStudy before anything is written
    if out is not None:
        for name, rows in export.export_to_directory(factory, out, study_id).items():
            yield out / name, rows
    if bundle_path is not None:
        for name, rows in bundle.write_bundle_file(factory, bundle_path, study_id).items():
            yield bundle_path / name, rows
    if preferences_path is not None:
        yield preferences_path, preferences.write_preferences_file(factory, preferences_path, study_id)
