"""Fitting a human model from a study's stored sessions.

Each served question's *first* answer is compared with the oracle's answer to the same question
(the first, because a retry study refuses a departing answer and the accepted one then agrees by
construction). Per query kind, each departure is counted among the questions that left room for it
(``other_move`` among those where the oracle prefers a move...), giving its rate and Wilson
interval; the first answers' response times are fitted with a lognormal (maximum likelihood on
ln ms) and checked with a Kolmogorov-Smirnov test (its p-value is optimistic, the parameters being
estimated from the same answers).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.core.fallible_human import DEPARTURES
from app.core.gridworld import GridMap
from app.core.oracle import simulated_human_for
from app.db import answers_table as db_answers
from app.db.models import ParticipantSession, SessionEvent
from app.db.studies import study_by_name
from app.services.participant.wire import answer_to_wire, query_from_json
from app.services.planning.model import HumanModel, KindModel, ModelError, RateEstimate, ResponseTimes
from app.services.planning.proportions import wilson_interval

STRICT = ("first", "second")
SESSIONS_PER_BATCH = 50


@dataclass(frozen=True)
class Observation:
    """One question's first answer beside the oracle's (wire values: preference, warning)."""

    kind: str
    oracle: tuple[str | None, bool | None]
    given: tuple[str | None, bool | None]
    response_ms: int | None


def departures_shown(observation: Observation) -> dict[str, bool]:
    """For each departure this question left room for: whether the answer showed it."""
    shown: dict[str, bool] = {}
    names = DEPARTURES.get(observation.kind, ())
    (oracle_preference, oracle_warning), (preference, warning) = observation.oracle, observation.given
    if "other_move" in names and oracle_preference is not None:
        if oracle_preference in STRICT:
            shown["other_move"] = preference in STRICT and preference != oracle_preference
            shown["no_preference"] = preference not in STRICT
        else:
            shown["invented_preference"] = preference in STRICT
    if "missed_warning" in names and oracle_warning is not None:
        if oracle_warning:
            shown["missed_warning"] = not warning
        else:
            shown["false_warning"] = bool(warning)
    return shown


def fit_observations(observations: Iterable[Observation], source: dict[str, Any]) -> HumanModel:
    """The model these first answers give (kinds never asked are left out)."""
    events: dict[str, dict[str, list[int]]] = {}  # kind -> departure -> [events, opportunities]
    times: dict[str, list[int]] = {}
    answers: dict[str, int] = {}
    for observation in observations:
        answers[observation.kind] = answers.get(observation.kind, 0) + 1
        if observation.response_ms is not None and observation.response_ms > 0:
            times.setdefault(observation.kind, []).append(observation.response_ms)
        counts = events.setdefault(observation.kind, {})
        for name, shown in departures_shown(observation).items():
            tally = counts.setdefault(name, [0, 0])
            tally[0] += int(shown)
            tally[1] += 1
    kinds = {}
    for kind in answers:
        departures = {}
        for name in DEPARTURES.get(kind, ()):
            k, n = events.get(kind, {}).get(name, [0, 0])
            low, high = wilson_interval(k, n)
            departures[name] = RateEstimate(k / n if n else 0.0, low, high, k, n)
        kinds[kind] = KindModel(departures, fit_response_times(times.get(kind, [])), answers[kind])
    return HumanModel(kinds, source)


def fit_response_times(milliseconds: Sequence[int]) -> ResponseTimes | None:
    """A lognormal by maximum likelihood (None with fewer than two times), with its KS check."""
    if len(milliseconds) < 2:
        return None
    logs = [math.log(ms) for ms in milliseconds]
    mu = sum(logs) / len(logs)
    sigma = math.sqrt(sum((x - mu) ** 2 for x in logs) / len(logs))
    ks_statistic = ks_p = None
    if sigma > 0:
        from scipy import stats

        # the frozen distribution's cdf, not "norm" with args: SciPy 1.18 passes those args to
        # its one-argument ndtr fast path and fails (TypeError), as the 3.12/3.13 runs showed
        result = stats.kstest(logs, stats.norm(mu, sigma).cdf)
        ks_statistic, ks_p = float(result.statistic), float(result.pvalue)
    return ResponseTimes(mu, sigma, "lognormal", len(logs), ks_statistic, ks_p)


def session_observations(
    participant_session: ParticipantSession, events: Sequence[SessionEvent]
) -> Iterator[Observation]:
    """The first answer of every answered question of one session (events in seq order)."""
    oracle = simulated_human_for(GridMap.from_ascii(participant_session.map_art.split("\n")))
    served: dict[str, Any] | None = None
    for event in events:
        if event.event_type == "query_served":
            served = dict(event.payload)
        elif event.event_type in ("answer", "answer_refused") and served is not None:
            payload = event.payload
            expected = answer_to_wire(oracle.answer(query_from_json(served)))
            response_ms = payload.get("response_ms")
            yield Observation(
                str(served["kind"]),
                expected,
                (_text(payload.get("preference")), _flag(payload.get("warning"))),
                int(response_ms) if isinstance(response_ms, int | float) else None,
            )
            served = None  # later attempts at this question are the retry rule's, not the human's first


def _text(value: object) -> str | None:
    return value if isinstance(value, str) else None


def _flag(value: object) -> bool | None:
    return value if isinstance(value, bool) else None


def fit_study(
    factory: sessionmaker[Session], study: str, session_ids: Sequence[int] | None = None, app_version: str = ""
) -> HumanModel:
    """The model of study ``study``'s finished, not excluded sessions (or of ``session_ids`` of it)."""
    with factory() as db:
        found = study_by_name(db, study)
        if found is None:
            raise ModelError(f"no study named {study!r}")
        study_id = found.id
    wanted = None if session_ids is None else set(session_ids)
    observations: list[Observation] = []
    used: list[int] = []
    after = 0
    while True:
        with factory() as db:
            batch = db_answers.session_batch(db, study_id, after, SESSIONS_PER_BATCH)
            chosen = [s for s in batch if _chosen(s, wanted)]
            events = db_answers.question_events(db, [s.id for s in chosen]) if chosen else []
            by_session: dict[int, list[SessionEvent]] = {s.id: [] for s in chosen}
            for event in events:
                by_session[event.session_id].append(event)
            for participant_session in chosen:
                used.append(participant_session.id)
                observations.extend(session_observations(participant_session, by_session[participant_session.id]))
        if len(batch) < SESSIONS_PER_BATCH:
            break
        after = batch[-1].id
    if wanted is not None and wanted - set(used):
        missing = ", ".join(str(i) for i in sorted(wanted - set(used)))
        raise ModelError(f"study {study!r} has no session {missing}")
    if not observations:
        raise ModelError(f"study {study!r} has no answered questions in the chosen sessions")
    source = {
        "method": "fit",
        "study": study,
        "sessions": used,
        "fitted_at": datetime.now(UTC).isoformat(timespec="seconds"),
        "app_version": app_version,
        "first_attempts": len(observations),
    }
    return fit_observations(observations, source)


def _chosen(participant_session: ParticipantSession, wanted: set[int] | None) -> bool:
    if wanted is not None:
        return participant_session.id in wanted
    return participant_session.status == "finished" and not participant_session.excluded


def study_human_model(factory: sessionmaker[Session], study: str, app_version: str = "") -> HumanModel | None:
    """The model of a study's finished sessions as its analysis page shows it (None before any)."""
    try:
        return fit_study(factory, study, app_version=app_version)
    except ModelError:
        return None
