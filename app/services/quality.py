"""Participant quality and time to train, per session, from its answers.csv rows.

Quality: agreement of the first answer sent with the simulated human, per question kind and
overall; refused answers; median response time; answers faster than a threshold the experimenter
sets. A session is flagged when its agreement is low or too many of its answers are very fast;
the flag only informs: the experimenter decides whether to exclude the session.

Time to train (the paper's human-study measure): wall time from the first to the last accepted
training answer, and active time, the same span with every pause longer than a threshold left out.
"""

from __future__ import annotations

import itertools
import statistics
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.services.answers_table import ALGORITHMS, answer_records
from app.services.columns import Column
from app.services.wire import QUERY_KINDS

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
    Column("flagged", "boolean", "Low agreement or too many very fast answers (see flag_reasons)."),
    Column("flag_reasons", "string", "Why the session is flagged, '; '-separated (empty if not)."),
    Column("train_wall_ms", "integer", "First to last accepted answer, server clock.", unit="ms"),
    Column("train_active_ms", "integer", "The same, without the pauses longer than pause_ms.", unit="ms"),
    Column("pause_ms", "integer", "The pause threshold used.", unit="ms"),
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
    }
    for kind in QUESTION_KINDS:
        record[f"agreement_{kind}"] = _agreement([r for r in questions if r["kind"] == kind])
    reasons = _flag_reasons(record["agreement"], fast, len(times), thresholds)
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
    factory: Factory, study_id: int | None = None, thresholds: Thresholds | None = None
) -> Iterator[Record]:
    """One quality record per session (of ``study_id``, or all), in id order."""
    limits = thresholds or Thresholds()
    yield from quality_of(answer_records(factory, study_id), limits)


def quality_of(records: Iterable[Mapping[str, Any]], thresholds: Thresholds) -> Iterator[Record]:
    """Group answers.csv records (in session order) into one quality record per session."""
    current: list[Mapping[str, Any]] = []
    for record in records:
        if current and record["session_id"] != current[0]["session_id"]:
            yield _of_rows(current, thresholds)
            current = []
        current.append(record)
    if current:
        yield _of_rows(current, thresholds)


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


_flag_cache: dict[tuple[int, int], dict[int, str | None]] = {}


def study_flags(factory: Factory, study_id: int, log_size: int) -> dict[int, str | None]:
    """session id -> flag reasons (None: not flagged) with the default thresholds, for the
    monitor; recomputed only when the study's log has grown (``log_size``: its events)."""
    key = (study_id, log_size)
    if key not in _flag_cache:
        for old in [k for k in _flag_cache if k[0] == study_id]:
            del _flag_cache[old]
        _flag_cache[key] = {q["session_id"]: q["flag_reasons"] for q in quality_records(factory, study_id)}
    return _flag_cache[key]
