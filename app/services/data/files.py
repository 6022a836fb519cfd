"""What `jpal export` writes: the CSV (or Parquet) directory, the bundle zip and/or the preferences JSONL."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from pathlib import Path

from sqlalchemy.orm import Session, sessionmaker

from app.services.data import bundle, export


def run_export(
    factory: sessionmaker[Session],
    study_id: int | None,
    out: Path | None,
    bundle_path: Path | None,
    preferences_path: Path | None,
    parquet: bool = False,
    quality_overrides: Mapping[str, float] | None = None,
) -> Iterator[tuple[Path, int]]:
    """Write what is asked for (``out`` as Parquet files if ``parquet``); (path, data rows) of
    each file written. quality.csv uses each study's thresholds, ``quality_overrides`` replacing
    the fields given."""
    if study_id is not None:
        export.study_label(factory, study_id)  # UnknownStudy before anything is written
    if out is not None:
        if parquet:
            from app.services.data.parquet_tables import export_parquet  # pyarrow: an optional extra

            written = export_parquet(factory, out, study_id, quality_overrides)
        else:
            written = export.export_to_directory(factory, out, study_id, quality_overrides)
        for name, rows in written.items():
            yield out / name, rows
    if bundle_path is not None:
        for name, rows in bundle.write_bundle_file(factory, bundle_path, study_id, quality_overrides).items():
            yield bundle_path / name, rows
    if preferences_path is not None:
        from app.services.data import preferences  # replays the agents: torch, only when asked for

        yield preferences_path, preferences.write_preferences_file(factory, preferences_path, study_id)
