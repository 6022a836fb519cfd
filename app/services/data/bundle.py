"""The study bundle: one zip with every exported table, the codebook, the study's configuration
and a ``datapackage.json`` (Frictionless Data Package with a Table Schema per table).

The Table Schema is made from the same ``Column`` definitions as the CSV headers and the codebook,
so the types, units and allowed values can never drift apart from what the files hold.
``load_bundle`` reads a bundle back into pandas DataFrames with the declared dtypes.
"""

from __future__ import annotations

import io
import json
import tempfile
import time
import zipfile
from collections.abc import Iterator, Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.db import study_changes
from app.db.models import Study
from app.services.data import export, export_columns
from app.services.data.columns import Column

if TYPE_CHECKING:
    import pandas as pd

Factory = sessionmaker[Session]

CSV_DATETIME_FORMAT = "%Y-%m-%dT%H:%M:%S.%fZ"  # export.TIME_FORMAT
FRICTIONLESS_TYPES = {
    "integer": "integer",
    "number": "number",
    "boolean": "boolean",
    "string": "string",
    "datetime": "datetime",
    "json": "object",
}
PANDAS_DTYPES = {"integer": "Int64", "number": "Float64", "string": "string", "boolean": "boolean"}
STUDY_FILE = "study.json"
PACKAGE_FILE = "datapackage.json"
CHUNK_BYTES = 64 * 1024


# ---- the schema -------------------------------------------------------------------------------


def field_schema(column: Column) -> dict[str, Any]:
    """The Frictionless Table Schema field of one column."""
    field: dict[str, Any] = {
        "name": column.name,
        "type": FRICTIONLESS_TYPES[column.type],
        "description": column.described(),
    }
    if column.type == "datetime":
        field["format"] = CSV_DATETIME_FORMAT
    if column.type == "boolean":
        field["trueValues"], field["falseValues"] = ["true"], ["false"]
    if column.unit:
        field["unit"] = column.unit
    if column.values:
        field["constraints"] = {"enum": list(column.values)}
    return field


# What identifies a row of each table, and which tables refer to a session of sessions.csv
# (frictionless checks both: a doubled row or a dangling session id fails validation).
PRIMARY_KEYS: dict[str, tuple[str, ...]] = {
    "sessions.csv": ("session_id",),
    "events.csv": ("session_id", "seq"),
    "answers.csv": ("session_id", "query_index"),
    "quality.csv": ("session_id",),
    "robot_moves.csv": ("session_id", "seq"),
    "questionnaire.csv": ("session_id", "item_id"),
    "codebook.csv": ("file", "column"),
}
SESSION_TABLE = "sessions.csv"


def table_schema(columns: Sequence[Column], file: str | None = None) -> dict[str, Any]:
    """The Table Schema of one CSV file: its fields in header order; an empty cell is missing;
    with ``file``, its primary key and its foreign key to sessions.csv (Table Schema's keys)."""
    schema: dict[str, Any] = {"fields": [field_schema(c) for c in columns], "missingValues": [""]}
    if file in PRIMARY_KEYS:
        key = PRIMARY_KEYS[file]
        schema["primaryKey"] = list(key) if len(key) > 1 else key[0]
    names = {c.name for c in columns}
    if file is not None and file != SESSION_TABLE and "session_id" in names:
        reference = {"resource": SESSION_TABLE.removesuffix(".csv"), "fields": "session_id"}
        schema["foreignKeys"] = [{"fields": "session_id", "reference": reference}]
    return schema


def data_package(name: str, files: Mapping[str, Sequence[Column]]) -> dict[str, Any]:
    """datapackage.json: one tabular resource per CSV file."""
    resources = [
        {
            "name": file.removesuffix(".csv"),
            "path": file,
            "profile": "tabular-data-resource",
            "format": "csv",
            "mediatype": "text/csv",
            "encoding": "utf-8",
            "schema": table_schema(columns, file),
        }
        for file, columns in files.items()
    ]
    return {
        "name": _package_name(name),
        "title": f"JPAL-HA Lab export: {name}",
        "description": "Tables of a JPAL-HA Lab study; the columns are described in codebook.csv.",
        "profile": "tabular-data-package",
        "resources": resources,
    }


def _package_name(name: str) -> str:
    """A Data Package name: lower-case letters, digits and -._ only."""
    cleaned = "".join(ch if ch.isalnum() or ch in "-._" else "-" for ch in name.lower()).strip("-")
    return cleaned or "jpal-study"


def bundle_files() -> dict[str, tuple[Column, ...]]:
    """Every table of a bundle with its columns (the codebook included)."""
    return {**export_columns.FILES, "codebook.csv": export_columns.CODEBOOK_COLUMNS}


# ---- writing ----------------------------------------------------------------------------------


def study_configurations(factory: Factory, study_id: int | None) -> list[dict[str, Any]]:
    """How the study (or every study) was configured, as stored, with the changes made to it
    since it was created (``changes``, oldest first: app.services.studies.edit)."""
    with factory() as db:
        query = select(Study).order_by(Study.id)
        if study_id is not None:
            query = query.where(Study.id == study_id)
        studies = db.scalars(query).all()
        return [{**_configuration(study), "changes": _changes(db, study.id)} for study in studies]


def _changes(db: Session, study_id: int) -> list[dict[str, Any]]:
    """Each logged change: when, by whom, which field, the stored values before and after."""
    return [
        {
            "changed_at": export.iso_utc(change.changed_at),
            "by": change.username,
            "field": change.field,
            "old": json.loads(change.old),
            "new": json.loads(change.new),
            "after_first_answer": change.launched,
        }
        for change in study_changes.changes_of_study(db, study_id)
    ]


# Study columns study.json leaves out: the entry key opens the study to anyone who has it, and
# the owner is an account id of this server. The completion and screen-out codes are secrets a
# participant types into the recruiting platform: study.json says whether one is set, not which.
NOT_EXPORTED = frozenset({"entry_key", "owner_id"})
WITHHELD = frozenset({"fixed_completion_code", "screenout_code"})
WITHHELD_VALUE = "(withheld)"


def _configuration(study: Study) -> dict[str, Any]:
    """Every option of the study as stored (each column of ``studies`` but ``NOT_EXPORTED``, so a
    new option is exported without a change here); the map as its rows."""
    configuration: dict[str, Any] = {}
    for column in Study.__table__.columns:
        name = column.key
        if name in NOT_EXPORTED:
            continue
        value = getattr(study, name)
        if name in WITHHELD and value is not None:
            value = WITHHELD_VALUE
        elif isinstance(value, datetime):
            value = export.iso_utc(value)
        elif name == "map_art":
            name, value = "map", value.split("\n") if value else None
        configuration[name] = value
    return configuration


def write_bundle(
    factory: Factory,
    target: IO[bytes],
    study_id: int | None = None,
    quality_overrides: Mapping[str, float] | None = None,
) -> dict[str, int]:
    """Write the bundle zip to ``target``; the number of data rows of each table."""
    name = export.study_label(factory, study_id) if study_id is not None else "all-studies"
    counts: dict[str, int] = {}
    sources = export.export_files(factory, study_id, quality_overrides)
    with zipfile.ZipFile(target, "w", compression=zipfile.ZIP_DEFLATED) as archive:
        for file, (columns, source) in sources.items():
            entry = zipfile.ZipInfo(file, date_time=time.gmtime()[:6])
            entry.compress_type = zipfile.ZIP_DEFLATED
            with archive.open(entry, "w") as raw, io.TextIOWrapper(raw, encoding="utf-8", newline="") as handle:
                counts[file] = export.write_csv(handle, columns, source())
        configuration = {"studies": study_configurations(factory, study_id)}
        archive.writestr(STUDY_FILE, json.dumps(configuration, indent=2, ensure_ascii=False) + "\n")
        package = data_package(name, {file: columns for file, (columns, _source) in sources.items()})
        archive.writestr(PACKAGE_FILE, json.dumps(package, indent=2, ensure_ascii=False) + "\n")
    return counts


def write_bundle_file(
    factory: Factory, path: Path, study_id: int | None = None, quality_overrides: Mapping[str, float] | None = None
) -> dict[str, int]:
    """``write_bundle`` to a file (written beside and renamed, so no half bundle is left)."""
    if study_id is not None:
        export.study_label(factory, study_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(path.name + ".partial")
    try:
        with export.open_private_binary(partial) as handle:  # participant data: owner-only, as the CSVs
            counts = write_bundle(factory, handle, study_id, quality_overrides)
        partial.replace(path)
    finally:
        partial.unlink(missing_ok=True)
    return counts


def bundle_chunks(factory: Factory, study_id: int | None = None) -> Iterator[bytes]:
    """The bundle's bytes for a download: written to a temporary file (spilled to disk past a few
    MB), then read back in chunks."""
    with tempfile.SpooledTemporaryFile(max_size=8 * 1024 * 1024) as spool:
        write_bundle(factory, spool, study_id)
        spool.seek(0)
        while chunk := spool.read(CHUNK_BYTES):
            yield chunk


# ---- reading back -----------------------------------------------------------------------------


def load_bundle(path: Path | str) -> dict[str, pd.DataFrame]:
    """Every table of a bundle as a DataFrame with the dtypes its datapackage.json declares:
    integer -> Int64, number -> Float64, boolean -> boolean, string -> string, datetime ->
    datetime64[us, UTC], object -> parsed JSON. Neutralised formula cells get their stored text back."""
    with zipfile.ZipFile(path) as archive:
        package = json.loads(archive.read(PACKAGE_FILE))
        return {
            resource["name"]: _frame(archive.read(resource["path"]), resource["schema"])
            for resource in package["resources"]
        }


def _frame(data: bytes, schema: Mapping[str, Any]) -> pd.DataFrame:
    import pandas as pd

    frame = pd.read_csv(io.BytesIO(data), dtype=str, keep_default_na=False, encoding="utf-8")
    for field in schema["fields"]:
        name = field["name"]
        frame[name] = _typed(pd, [None if v == "" else v for v in frame[name]], field["type"])
    return frame


def _typed(pd: Any, cells: list[str | None], kind: str) -> Any:
    """The cells of one column (None: missing) as the array of their declared type."""
    if kind == "integer":
        return pd.array([None if v is None else int(v) for v in cells], dtype="Int64")
    if kind == "number":
        return pd.array([None if v is None else float(v) for v in cells], dtype="Float64")
    if kind == "boolean":
        return pd.array([None if v is None else v == "true" for v in cells], dtype="boolean")
    if kind == "datetime":
        moments = pd.to_datetime(pd.Series(cells, dtype=object), format=CSV_DATETIME_FORMAT, utc=True)
        return moments.astype("datetime64[us, UTC]").array  # microseconds, as written (an empty column too)
    if kind == "object":
        return [None if v is None else json.loads(_restored(v)) for v in cells]
    return pd.array([None if v is None else _restored(v) for v in cells], dtype="string")


def _restored(text: str) -> str:
    """A cell's stored text: without the apostrophe ``export.neutralise`` put before a formula."""
    if text.startswith("'") and text[1:].startswith(export.FORMULA_STARTS):
        return text[1:]
    return text
