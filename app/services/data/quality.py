"""Participant quality and time to train, per session, from its answers.csv rows.

Quality: agreement of the first answer sent with the simulated human, per question kind and
overall; refused answers; median response time; answers faster than a threshold the experimenter
sets. A session is flagged when its agreement is low or too many of its answers are very fast;
the flag only informs: the experimenter decides whether to exclude the session.

Time to train (the paper's human-study measure): wall time from the first to the last accepted
training answer, and active time, the same span with every pause longer than a threshold left out.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import statistics
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.db import quality_thresholds as db_thresholds
from app.db import sessions as stored_sessions
from app.errors import Invalid
from app.form_numbers import decimal_number
from app.services.data.answers_table import ALGORITHMS, answer_records
from app.services.data.columns import Column
from app.services.participant.wire import QUERY_KINDS

QUESTION_KINDS: tuple[str, ...] = tuple(kind for kind in QUERY_KINDS.values() if kind != "episode_gate")
DEFAULT_FAST_MS = 300  # quicker than reading the board: not a considered answer
DEFAULT_PAUSE_MS = 60_000
MIN_AGREEMENT = 0.8
MAX_FAST_SHARE = 0.25

Factory = sessionmaker[Session]
Record = dict[str, Any]


@dataclass(frozen=True)
class Thresholds:
    """What the experimenter sets: very fast answers are under ``fast_ms``; pauses over
    ``pause_ms`` do not count as active time; a session is flagged below ``min_agreement`` or
    above ``max_fast_share`` very fast answers."""

    fast_ms: int = DEFAULT_FAST_MS
    pause_ms: int = DEFAULT_PAUSE_MS
    min_agreement: float = MIN_AGREEMENT
    max_fast_share: float = MAX_FAST_SHARE

    def __post_init__(self) -> None:
        for name, (low, high) in THRESHOLD_RANGES.items():
            value = getattr(self, name)
            kind = int if name.endswith("_ms") else float
            if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
                raise ThresholdsInvalid(f"{name}: {value!r} is not a number")
            if kind is int and value != int(value):
                raise ThresholdsInvalid(f"{name}: {value!r} is not a whole number of ms")
            if not low <= value <= high:
                raise ThresholdsInvalid(f"{name}: {value} is outside {low} to {high}")
            object.__setattr__(self, name, kind(value))

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


class ThresholdsInvalid(Invalid):
    """A quality threshold that is not a number in its range."""


# What each threshold may be: very fast answers under up to 1 min, pauses from 1 s to 1 h, the
# flag's limits as shares.
THRESHOLD_RANGES: dict[str, tuple[float, float]] = {
    "fast_ms": (0, 60_000),
    "pause_ms": (1_000, 3_600_000),
    "min_agreement": (0.0, 1.0),
    "max_fast_share": (0.0, 1.0),
}
THRESHOLD_LABELS = {
    "fast_ms": "A very fast answer is under (ms)",
    "pause_ms": "Active time leaves out pauses over (ms)",
    "min_agreement": "Flag agreement below (0 to 1)",
    "max_fast_share": "Flag a share of very fast answers above (0 to 1)",
}


def parse_thresholds(form: Mapping[str, str]) -> Thresholds:
    """Thresholds from text fields (the dashboard's form), each checked against its range."""
    values: dict[str, float] = {}
    for name in THRESHOLD_RANGES:
        text = (form.get(name) or "").strip()
        try:
            values[name] = decimal_number(text)
        except ValueError:
            raise ThresholdsInvalid(f"{name}: {text[:40]!r} is not a number") from None
    return Thresholds(**values)  # type: ignore[arg-type]  # whole ms are checked there


def study_thresholds(factory: Factory, study_id: int) -> Thresholds:
    """The thresholds the experimenter set for the study (the defaults if none)."""
    return thresholds_by_study(factory, [study_id]).get(study_id, Thresholds())


def thresholds_by_study(factory: Factory, study_ids: Sequence[int] | None = None) -> dict[int, Thresholds]:
    """study id -> its stored thresholds (studies that set none are missing: the defaults)."""
    with factory() as db:
        stored = db_thresholds.stored_thresholds(db, study_ids)
    return {study_id: Thresholds(**values) for study_id, values in stored.items()}  # type: ignore[arg-type]


def set_study_thresholds(factory: Factory, study_id: int, thresholds: Thresholds) -> None:
    """Store the study's thresholds (``StudyNotFound`` if there is no such study)."""
    from app.errors import StudyNotFound

    with factory() as db, db.begin():
        if stored_sessions.study_by_id(db, study_id) is None:
            raise StudyNotFound(f"no study has id {study_id}")
        db_thresholds.store_thresholds(db, study_id, thresholds.as_dict())


def with_overrides(thresholds: Thresholds, overrides: Mapping[str, float] | None) -> Thresholds:
    """``thresholds`` with the given fields replaced (checked again)."""
    return dataclasses.replace(thresholds, **overrides) if overrides else thresholds  # type: ignore[arg-type]


QUALITY_COLUMNS: tuple[Column, ...] = (
    Column("session_id", "integer", "Participant session id (sessions.csv)."),
    Column("algorithm", "string", "The session's algorithm.", values=ALGORITHMS),
    Column("excluded", "boolean", "Excluded from analysis by the experimenter."),
    Column("questions", "integer", "Questions answered (episode gates left out)."),
    Column("agreement", "number", "Share of questions whose first answer agreed with the simulated human."),
    *(
        Column(f"agreement_{kind}", "number", f"The same share among {kind} questions (empty if none).")
        for kind in QUESTION_KINDS
    ),
    Column("refused", "integer", "Answers refused (retry mode)."),
    Column("median_response_ms", "integer", "Median browser response time of the accepted answers.", unit="ms"),
    Column("fast_answers", "integer", "Accepted answers under fast_ms."),
    Column("fast_ms", "integer", "The very-fast threshold used (set by the experimenter).", unit="ms"),
    Column(
        "simulated",
        "boolean",
        "The session was played by a simulated participant (`jpal bot`): never flagged, it is no person.",
    ),
    Column("flagged", "boolean", "Low agreement or too many very fast answers (see flag_reasons)."),
    Column("flag_reasons", "string", "Why the session is flagged, '; '-separated (empty if not)."),
    Column("train_wall_ms", "integer", "First to last accepted answer, server clock.", unit="ms"),
    Column("train_active_ms", "integer", "The same, without the pauses longer than pause_ms.", unit="ms"),
    Column("pause_ms", "integer", "The pause threshold used.", unit="ms"),
    Column("min_agreement", "number", "The flag's agreement limit used (set by the experimenter)."),
    Column("max_fast_share", "number", "The flag's limit on the share of very fast answers used."),
)


def session_quality(
    session_id: int, algorithm: str, excluded: bool, rows: Sequence[Mapping[str, Any]], thresholds: Thresholds
) -> Record:
    """The quality and time-to-train record of one session from its answers.csv records."""
    questions = [r for r in rows if r["is_question"] and r.get("attempts")]
    answered = [r for r in rows if r["answered"]]
    times = [int(r["response_ms"]) for r in answered if r.get("response_ms") is not None]
    fast = sum(1 for t in times if t < thresholds.fast_ms)
    record: Record = {
        "session_id": session_id,
        "algorithm": algorithm,
        "excluded": excluded,
        "questions": len(questions),
        "agreement": _agreement(questions),
        "refused": sum(int(r.get("refused_attempts") or 0) for r in rows),
        "median_response_ms": round(statistics.median(times)) if times else None,
        "fast_answers": fast,
        "fast_ms": thresholds.fast_ms,
        "pause_ms": thresholds.pause_ms,
        "min_agreement": thresholds.min_agreement,
        "max_fast_share": thresholds.max_fast_share,
    }
    for kind in QUESTION_KINDS:
        record[f"agreement_{kind}"] = _agreement([r for r in questions if r["kind"] == kind])
    # A bot answers in a millisecond by design: its session is marked, and kept out of the flags
    # that are there to find careless people.
    record["simulated"] = any(r.get("simulated") for r in rows)
    reasons = [] if record["simulated"] else _flag_reasons(record["agreement"], fast, len(times), thresholds)
    record["flagged"], record["flag_reasons"] = bool(reasons), "; ".join(reasons) or None
    record["train_wall_ms"], record["train_active_ms"] = training_time(answered, thresholds.pause_ms)
    return record


def _agreement(questions: Sequence[Mapping[str, Any]]) -> float | None:
    if not questions:
        return None
    return sum(1 for r in questions if r.get("first_attempt_agreed")) / len(questions)


def _flag_reasons(agreement: float | None, fast: int, answers: int, thresholds: Thresholds) -> list[str]:
    reasons = []
    if agreement is not None and agreement < thresholds.min_agreement:
        reasons.append(f"agreement {agreement:.0%} < {thresholds.min_agreement:.0%}")
    if answers and fast / answers > thresholds.max_fast_share:
        reasons.append(f"{fast / answers:.0%} of answers under {thresholds.fast_ms} ms")
    return reasons


def training_time(answered: Sequence[Mapping[str, Any]], pause_ms: int) -> tuple[int | None, int | None]:
    """(wall, active) ms between the first and the last accepted training answer (server clock)."""
    moments = sorted(r["received_at"] for r in answered if r.get("received_at") and r.get("phase") == "training")
    if not moments:
        return None, None
    gaps = [(b - a).total_seconds() * 1000 for a, b in itertools.pairwise(moments)]
    return round(sum(gaps)), round(sum(g for g in gaps if g <= pause_ms))


def quality_records(
    factory: Factory,
    study_id: int | None = None,
    thresholds: Thresholds | None = None,
    overrides: Mapping[str, float] | None = None,
) -> Iterator[Record]:
    """One quality record per session (of ``study_id``, or all), in id order: with ``thresholds``
    if given, else with each session's study's own (the defaults where the experimenter set
    none), the fields in ``overrides`` replaced (`jpal export --fast-ms ...`)."""
    if thresholds is not None:
        fixed = with_overrides(thresholds, overrides)
        yield from _quality_of(answer_records(factory, study_id), lambda _study: fixed)
        return
    stored = thresholds_by_study(factory, None if study_id is None else [study_id])
    default = with_overrides(Thresholds(), overrides)
    per_study = {key: with_overrides(value, overrides) for key, value in stored.items()}
    yield from _quality_of(answer_records(factory, study_id), lambda study: per_study.get(study, default))


def quality_of(records: Iterable[Mapping[str, Any]], thresholds: Thresholds) -> Iterator[Record]:
    """Group answers.csv records (in session order) into one quality record per session."""
    yield from _quality_of(records, lambda _study: thresholds)


def _quality_of(records: Iterable[Mapping[str, Any]], limits: Callable[[int], Thresholds]) -> Iterator[Record]:
    current: list[Mapping[str, Any]] = []
    for record in records:
        if current and record["session_id"] != current[0]["session_id"]:
            yield _of_rows(current, limits(current[0]["study_id"]))
            current = []
        current.append(record)
    if current:
        yield _of_rows(current, limits(current[0]["study_id"]))


def _of_rows(rows: Sequence[Mapping[str, Any]], thresholds: Thresholds) -> Record:
    first = rows[0]
    return session_quality(first["session_id"], first["algorithm"], bool(first.get("excluded")), rows, thresholds)


@dataclass(frozen=True)
class TrainingTimeSummary:
    algorithm: str
    n: int
    wall_mean_s: float | None
    wall_sd_s: float | None
    active_mean_s: float | None
    active_sd_s: float | None


def training_time_by_algorithm(quality: Iterable[Mapping[str, Any]]) -> list[TrainingTimeSummary]:
    """Per algorithm, mean ± population s.d. (as Table 1) of the sessions' wall and active time,
    in seconds; sessions that are excluded or have no answer are left out."""
    walls: dict[str, list[float]] = {}
    actives: dict[str, list[float]] = {}
    for record in quality:
        if record.get("excluded") or record.get("train_wall_ms") is None:
            continue
        walls.setdefault(record["algorithm"], []).append(record["train_wall_ms"] / 1000)
        actives.setdefault(record["algorithm"], []).append(record["train_active_ms"] / 1000)
    order = [a for a in ALGORITHMS if a in walls] + sorted(set(walls) - set(ALGORITHMS))
    return [TrainingTimeSummary(a, len(walls[a]), *_mean_sd(walls[a]), *_mean_sd(actives[a])) for a in order]


def _mean_sd(values: Sequence[float]) -> tuple[float | None, float | None]:
    if not values:
        return None, None
    return statistics.fmean(values), statistics.pstdev(values)


_flag_cache: dict[tuple[int, int, Thresholds], dict[int, str | None]] = {}


def study_flags(factory: Factory, study_id: int, log_size: int) -> dict[int, str | None]:
    """session id -> flag reasons (None: not flagged) with the study's thresholds, for the
    monitor; recomputed only when the study's log has grown (``log_size``: its events) or its
    thresholds changed."""
    thresholds = study_thresholds(factory, study_id)
    key = (study_id, log_size, thresholds)
    if key not in _flag_cache:
        for old in [k for k in _flag_cache if k[0] == study_id]:
            del _flag_cache[old]
        records = quality_records(factory, study_id, thresholds)
        _flag_cache[key] = {q["session_id"]: q["flag_reasons"] for q in records}
    return _flag_cache[key]
