"""CSV export of participant sessions, their event logs and the other tables, and the codebook.

The columns of every file are defined in app/services/data/export_columns.py; this module reads the
records and writes them: the CSV files, ``codebook.csv`` and ``docs/codebook.md``
(``python -m app.services.data.export docs/codebook.md``).
Rows are read in batches, each in its own short transaction, and written as they come, so an
export never holds a whole table in memory nor a database lock for the length of a download.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import re
import statistics
import sys
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, BinaryIO, TextIO

from sqlalchemy.orm import Session, sessionmaker

from app.core.metrics import COUNTER_NAMES
from app.db import exports
from app.db import robot as robot_queries
from app.db.models import ParticipantSession, SessionEvent
from app.errors import NotFound
from app.services.data.answers_table import ANSWER_COLUMNS, answer_records
from app.services.data.columns import Column
from app.services.data.export_columns import (
    ANSWER_KINDS,
    CODEBOOK_COLUMNS,
    EVENT_COLUMNS,
    FILES,
    FINAL_EXTRAS,
    ROBOT_MOVE_COLUMNS,
    SESSION_COLUMNS,
)
from app.services.data.protocol_records import QUESTIONNAIRE_COLUMNS, questionnaire_records
from app.services.data.protocol_records import session_fields as protocol_fields
from app.services.data.quality import QUALITY_COLUMNS, quality_records
from app.services.participant import idle
from app.services.participant.skips import diverged_at

BATCH_SIZE = 500
ROWS_PER_CHUNK = 200
FORMULA_STARTS = ("=", "+", "-", "@", "\t", "\r")
PLAIN_NUMBER = re.compile(r"-?\d+(\.\d+)?([eE][-+]?\d+)?")
TIME_FORMAT = "%Y-%m-%dT%H:%M:%S.%fZ"


class UnknownStudy(NotFound):
    """The study to export does not exist."""


CONVENTIONS = (
    "UTF-8, comma-separated, one header row, rows end with CRLF (RFC 4180).",
    "An empty cell means no value (the field does not apply to the row, or is not known yet).",
    "datetime: ISO 8601 in UTC with microseconds and a Z, e.g. 2026-12-14T22:05:03.123456Z.",
    "Durations are integer milliseconds (means and medians rounded to the nearest ms).",
    "boolean: true or false. json: a JSON object with sorted keys.",
    "Moves (action, first, second) are 0 North (UP), 1 South (DOWN), 2 West (LEFT), 3 East (RIGHT).",
    "Positions are 0-based [row, column] of the map, row 0 at the top.",
    "Spreadsheet formulas are neutralised: a text cell that starts with =, +, -, @, a tab or a carriage "
    "return gets a leading apostrophe (') so that a spreadsheet shows it as text; cells that are plain "
    "numbers (optional minus, digits, optional decimals and exponent, e.g. -51 or -0.5) are left as they "
    "are. To get a stored value back, drop the apostrophe of a cell that starts with an apostrophe followed "
    "by one of these characters.",
)


_EVENT_FIELDS = frozenset(c.name for c in EVENT_COLUMNS[5:-1])  # payload fields with a column of their own

Record = Mapping[str, Any]
Factory = sessionmaker[Session]


# ---- cells ------------------------------------------------------------------------------------


def iso_utc(value: datetime) -> str:
    """ISO 8601 UTC with microseconds and Z; a naive time (as SQLite returns them) is UTC."""
    aware = value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)
    return aware.strftime(TIME_FORMAT)


def neutralise(text: str) -> str:
    """``text`` with a leading apostrophe if a spreadsheet would run it as a formula; plain
    numbers such as -51 are left alone."""
    if text.startswith(FORMULA_STARTS) and not PLAIN_NUMBER.fullmatch(text):
        return "'" + text
    return text


def cell(value: object) -> str:
    """The CSV text of one value (see ``CONVENTIONS``)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return _number(value)
    if isinstance(value, datetime):
        return iso_utc(value)
    if isinstance(value, dict | list):
        value = json.dumps(value, sort_keys=True, ensure_ascii=False)
    return neutralise(str(value))


def _number(value: float) -> str:
    if not math.isfinite(value):
        return ""
    return str(int(value)) if value.is_integer() else repr(value)


def _time(text: object) -> datetime | None:
    return datetime.fromisoformat(text) if isinstance(text, str) else None


def _row(columns: Sequence[Column], record: Record) -> list[str]:
    return [cell(record.get(column.name)) for column in columns]


# ---- records ----------------------------------------------------------------------------------


def study_label(factory: Factory, study_id: int) -> str:
    """The study's name; ``UnknownStudy`` if there is none with this id."""
    with factory() as db:
        name = exports.study_name(db, study_id)
    if name is None:
        raise UnknownStudy(f"no study has id {study_id}")
    return name


def session_records(
    factory: Factory, study_id: int | None = None, batch_size: int = BATCH_SIZE, include_preview: bool = False
) -> Iterator[Record]:
    """One record per participant session (of ``study_id``, or of all studies), in id order; the
    experimenter's preview sessions (label "preview") only if asked."""
    idle.expire_idle_of_study(factory, study_id)  # timed_out is a status: brought up to date on read
    after = 0
    while True:
        with factory() as db:
            rows = exports.session_batch(db, study_id, after, batch_size, include_preview)
            ids = [row[0].id for row in rows]
            times = _times_by_session(exports.response_times(db, ids)) if rows else {}
            protocol = protocol_fields(db, ids) if rows else {}
            records = [
                {**_session_record(ps, name, finished, times.get(ps.id, {})), **protocol.get(ps.id, {})}
                for ps, name, finished in rows
            ]
        yield from records
        if len(rows) < batch_size:
            return
        after = rows[-1][0].id


def _times_by_session(rows: Iterable[tuple[int, str, int]]) -> dict[int, dict[str, list[int]]]:
    times: dict[int, dict[str, list[int]]] = defaultdict(lambda: defaultdict(list))
    for session_id, kind, response_ms in rows:
        times[session_id][kind].append(response_ms)
    return times


def _session_record(
    ps: ParticipantSession, study: str, finished: SessionEvent | None, times: Mapping[str, list[int]]
) -> dict[str, Any]:
    record: dict[str, Any] = {name: getattr(ps, name) for name in _SESSION_ATTRIBUTES}
    record.update(session_id=ps.id, study=study, map="/".join(ps.map_art.split("\n")), url_params=ps.url_params)
    record["replay_diverged_at"] = diverged_at(ps)
    record.update(consent=ps.consent_choice, consent_at=ps.consent_at, questionnaire_at=ps.questionnaire_at)
    counters = finished.payload if finished is not None else {}
    for name in (*COUNTER_NAMES, *FINAL_EXTRAS):
        record[f"final_{name}"] = counters.get(name)
    for kind in ANSWER_KINDS:
        record.update(timing_summary(kind, times.get(kind, [])))
    return record


_SESSION_ATTRIBUTES = (
    "study_id",
    "label",
    "algorithm",
    "setting",
    "p_btfq",
    "p_rec",
    "p_atfq",
    "seed",
    "answer_check",
    "numerics",
    "machine",
    "replay_skips",
    "atfq_state",
    "status",
    "excluded",
    "completion_code",
    "created_at",
    "started_at",
    "finished_at",
    "last_activity_at",
    "answers_count",
    "events_count",
    "misses",
    "platform",
    "platform_id",
    "idle_limit_s",
)


def timing_summary(kind: str, response_ms: Sequence[int]) -> dict[str, int | None]:
    """Count, total, mean and median (nearest ms) of one kind's response times."""
    if not response_ms:
        return {f"{kind}_answers": 0, f"{kind}_total_ms": 0, f"{kind}_mean_ms": None, f"{kind}_median_ms": None}
    return {
        f"{kind}_answers": len(response_ms),
        f"{kind}_total_ms": sum(response_ms),
        f"{kind}_mean_ms": math.floor(statistics.fmean(response_ms) + 0.5),
        f"{kind}_median_ms": math.floor(statistics.median(response_ms) + 0.5),
    }


def event_records(
    factory: Factory, study_id: int | None = None, batch_size: int = BATCH_SIZE, include_preview: bool = False
) -> Iterator[Record]:
    """One flattened record per logged event (of ``study_id``, or all), in (session, seq) order;
    of the experimenter's preview sessions only if asked."""
    after = (0, -1)
    while True:
        with factory() as db:
            events = exports.event_batch(db, study_id, after, batch_size, include_preview)
            records = [flatten_event(event) for event in events]
        yield from records
        if len(events) < batch_size:
            return
        after = (events[-1].session_id, events[-1].seq)


def flatten_event(event: SessionEvent) -> dict[str, Any]:
    """The event as the fixed columns of events.csv. Payload fields without a column (and the
    whole payload of a finished event: its counters) go to ``extra``."""
    record: dict[str, Any] = {
        "session_id": event.session_id,
        "seq": event.seq,
        "event_type": event.event_type,
        "query_index": event.query_index,
        "created_at": event.created_at,
    }
    payload = dict(event.payload)
    if event.event_type != "finished":
        payload.pop("seq", None)  # a served query's number: the event's query_index
        record.update(_flat_payload(payload))
    record["extra"] = payload or None
    return record


def _flat_payload(payload: dict[str, Any]) -> dict[str, Any]:
    """Pop the fields that have columns off ``payload``; return them flattened."""
    flat: dict[str, Any] = {}
    for key in ("position", "from", "to"):
        position = payload.pop(key, None)
        if isinstance(position, list) and len(position) == 2:
            flat[f"{key}_row"], flat[f"{key}_col"] = position
    for key in ("first", "second", "action"):
        if isinstance(payload.get(key), dict):
            payload[key] = payload[key].get("action")
    if isinstance(payload.get("board"), list):
        payload["board"] = "/".join(str(row) for row in payload["board"])
    for key in ("served_at", "received_at"):
        if key in payload:
            payload[key] = _time(payload[key])
    for key in _EVENT_FIELDS.intersection(payload):
        flat[key] = payload.pop(key)
    return flat


def robot_move_records(factory: Factory, study_id: int | None = None) -> Iterator[Record]:
    """One record per acknowledged robot command (app.services.robot.channel), by session and number."""
    with factory() as db:
        acks = robot_queries.acks_of_study(db, study_id)
        records = [{name: getattr(ack, name) for name in (c.name for c in ROBOT_MOVE_COLUMNS)} for ack in acks]
    yield from records


def codebook_records() -> Iterator[Record]:
    """One record per column of every exported table."""
    for file, columns in FILES.items():
        for column in columns:
            yield {"file": file, "column": column.name, "type": column.type, "description": column.described()}


# ---- writing ----------------------------------------------------------------------------------


def csv_chunks(
    columns: Sequence[Column], records: Iterable[Record], rows_per_chunk: int = ROWS_PER_CHUNK
) -> Iterator[str]:
    """The CSV text (header, then rows) in chunks of ``rows_per_chunk`` rows, for streaming."""
    buffer = io.StringIO()
    writer = csv.writer(buffer)
    writer.writerow([column.name for column in columns])
    for index, record in enumerate(records, 1):
        writer.writerow(_row(columns, record))
        if index % rows_per_chunk == 0:
            yield _take(buffer)
    yield _take(buffer)


def _take(buffer: io.StringIO) -> str:
    text = buffer.getvalue()
    buffer.seek(0)
    buffer.truncate()
    return text


def write_csv(handle: TextIO, columns: Sequence[Column], records: Iterable[Record]) -> int:
    """Write the header and one row per record to ``handle``; return the number of rows."""
    writer = csv.writer(handle)
    writer.writerow([column.name for column in columns])
    count = 0
    for record in records:
        writer.writerow(_row(columns, record))
        count += 1
    return count


ExportSource = tuple[tuple[Column, ...], Callable[[], Iterable[Record]]]


def export_files(
    factory: Factory, study_id: int | None = None, quality_overrides: Mapping[str, float] | None = None
) -> dict[str, ExportSource]:
    """file name -> (columns, record source) of the export files; quality.csv with each study's
    thresholds, the fields of ``quality_overrides`` replaced (`jpal export --fast-ms ...`)."""
    return {
        "sessions.csv": (SESSION_COLUMNS, lambda: session_records(factory, study_id)),
        "events.csv": (EVENT_COLUMNS, lambda: event_records(factory, study_id)),
        "answers.csv": (ANSWER_COLUMNS, lambda: answer_records(factory, study_id)),
        "quality.csv": (QUALITY_COLUMNS, lambda: quality_records(factory, study_id, overrides=quality_overrides)),
        "robot_moves.csv": (ROBOT_MOVE_COLUMNS, lambda: robot_move_records(factory, study_id)),
        "questionnaire.csv": (QUESTIONNAIRE_COLUMNS, lambda: questionnaire_records(factory, study_id)),
        "codebook.csv": (CODEBOOK_COLUMNS, codebook_records),
    }


def open_private(path: Path, newline: str = "") -> TextIO:
    """``path`` opened for writing text (CSV, JSONL), created or truncated, with mode 0600
    whatever the umask (an existing file is narrowed to it as well)."""
    return os.fdopen(_private_descriptor(path), "w", newline=newline, encoding="utf-8")


def open_private_binary(path: Path) -> BinaryIO:
    """``path`` opened for writing bytes (a bundle's zip), mode 0600 as ``open_private``."""
    return os.fdopen(_private_descriptor(path), "wb")


def _private_descriptor(path: Path) -> int:
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    os.fchmod(descriptor, 0o600)
    return descriptor


def export_to_directory(
    factory: Factory, out_dir: Path, study_id: int | None = None, quality_overrides: Mapping[str, float] | None = None
) -> dict[str, int]:
    """Write sessions.csv, events.csv, answers.csv, quality.csv, robot_moves.csv, questionnaire.csv and
    codebook.csv into
    ``out_dir`` (created if missing);
    return the number of data rows of each."""
    if study_id is not None:
        study_label(factory, study_id)
    out_dir.mkdir(parents=True, exist_ok=True, mode=0o700)
    counts = {}
    for name, (columns, source) in export_files(factory, study_id, quality_overrides).items():
        with open_private(out_dir / name) as handle:  # participant data: owner-only
            counts[name] = write_csv(handle, columns, source())
    return counts


# ---- the codebook as Markdown -----------------------------------------------------------------


def codebook_markdown() -> str:
    """docs/codebook.md: the conventions and every column of every file."""
    lines = [
        "# Export codebook",
        "",
        "<!-- Generated from app/services/data/export.py by `python -m app.services.data.export docs/codebook.md`;"
        " do not edit by hand. -->",
        "",
        "`jpal export` and the dashboard's export links write `sessions.csv` (one row per participant",
        "session), `events.csv` (one row per event of a session's log), `answers.csv` (one row per",
        "question served, with its answer), `quality.csv` (one row per session: agreement with the",
        "simulated human, very fast answers, the quality flag and the time to train, with the study's",
        "thresholds; simulated sessions are marked and never flagged), `robot_moves.csv` (one row per",
        "robot command acknowledged, docs/robot.md), `questionnaire.csv` (one row per questionnaire",
        "item answer, docs/study-protocol.md) and `codebook.csv` (this table, with the columns file,",
        "column, type, description). `jpal export --bundle` zips them with `study.json` (every option",
        "of the study) and a `datapackage.json` (Frictionless Table Schemas with each table's primary",
        "key and its foreign key to sessions.csv) made from the same column definitions; see docs/data.md.",
        "",
        "## Conventions",
        "",
        *[f"- {rule}" for rule in CONVENTIONS],
    ]
    for file, columns in FILES.items():
        lines += ["", f"## {file}", "", "| column | type | description |", "|---|---|---|"]
        lines += [f"| `{c.name}` | {c.type} | {c.described().replace('|', '&#124;')} |" for c in columns]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    target = Path(sys.argv[1]) if len(sys.argv) > 1 else Path("docs/codebook.md")
    target.write_text(codebook_markdown(), encoding="utf-8")
