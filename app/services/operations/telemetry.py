"""What a lab server tells its operator: the app's own events as log lines (logger
``jpal.events``) and its Prometheus metrics (prometheus_client).

Events name sessions and runs by their ids, never by a participant token. With ``jpal serve
--workers N`` the metrics are kept per process in ``PROMETHEUS_MULTIPROC_DIR`` (set by the
parent before the workers start) and summed when ``/metrics`` is read.
"""

from __future__ import annotations

import logging

from prometheus_client import Counter, Histogram

events = logging.getLogger("jpal.events")

# Training one answer takes from milliseconds (early questions) to a few seconds.
TRAINING_BUCKETS = (0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0)

TRAINING_SECONDS = Histogram(
    "jpal_training_seconds", "Time the agent spent training on one accepted answer.", buckets=TRAINING_BUCKETS
)
ANSWERS_STORED = Counter("jpal_answers_stored", "Participant answers committed to the database.")
ANSWERS_REFUSED = Counter("jpal_answers_refused", "Answers refused by the retry answer check (not stored).")
SESSION_EVENTS = Counter(
    "jpal_session_events",
    "Participant sessions started, finished, abandoned, failed or diverged (a replay left the record).",
    ["event"],
)
RUNS_FAILED = Counter("jpal_simulation_runs_failed", "Simulation runs that ended in an error.")


def _event(name: str, message: str, *args: object, level: int = logging.INFO, **fields: object) -> None:
    events.log(level, message, *args, extra={"event": name, **fields})


def training_done(seconds: float) -> None:
    TRAINING_SECONDS.observe(seconds)


def answer_stored(session_id: int, index: int) -> None:
    ANSWERS_STORED.inc()
    if index == 0:
        SESSION_EVENTS.labels("started").inc()
        _event("session_started", "session %d started", session_id, session_id=session_id)


def session_finished(session_id: int, answers: int) -> None:
    SESSION_EVENTS.labels("finished").inc()
    _event("session_finished", "session %d finished after %d answers", session_id, answers, session_id=session_id)


def session_abandoned(session_id: int) -> None:
    SESSION_EVENTS.labels("abandoned").inc()
    _event("session_abandoned", "session %d abandoned", session_id, session_id=session_id)


def session_failed(session_id: int) -> None:
    SESSION_EVENTS.labels("failed").inc()
    _event("session_failed", "session %d failed", session_id, level=logging.ERROR, session_id=session_id)


def session_diverged(session_id: int, index: int, count: int, recorded_on: str | None, replayed_on: str) -> None:
    """A rebuild did not reproduce the session's stored answers from ``index`` on (another machine
    signature); the session goes on from the answers before it."""
    SESSION_EVENTS.labels("diverged").inc()
    _event(
        "session_diverged",
        "session %d: the replay on %s left the stored answers at answer %d of %d (recorded on %s); going on from"
        " the answers before it, the rest kept and not replayed",
        session_id,
        replayed_on,
        index,
        count,
        recorded_on,
        level=logging.WARNING,
        session_id=session_id,
    )


def answer_refused(session_id: int, index: int, *, logged: bool = True, cap_reached: bool = False) -> None:
    """Every refusal is counted; only those the event log keeps get a line, and the one that
    reaches the study's refusal cap says so (the later ones for that question are silent)."""
    ANSWERS_REFUSED.inc()
    if not logged:
        return
    if cap_reached:
        _event(
            "refusal_cap_reached",
            "session %d: answer %d refused; refusal cap reached, further refusals of this question are counted only",
            session_id,
            index,
            session_id=session_id,
        )
        return
    _event("answer_refused", "session %d: answer %d refused", session_id, index, session_id=session_id)


def run_failed(run_id: int, error: str) -> None:
    RUNS_FAILED.inc()
    _event("run_failed", "simulation run %d failed: %s", run_id, error, level=logging.ERROR, run_id=run_id)
