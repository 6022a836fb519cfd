"""Stored simulation runs: a ``SimulationRun`` row, its trials run on a trial backend (local
processes, or Ray tasks) and stored one ``SimulationTrial`` row each, committed in batches so
that the progress is visible.

A run's status goes queued → running → finished, or failed with the error stored. Runs come from
``jpal simulate --save`` (source "cli") or from the dashboard (source "dashboard"), where the
``DashboardRunner`` runs them one at a time in a background thread: a run launched while another
is running waits in a queue (at most ``MAX_PENDING_DASHBOARD_RUNS`` waiting or running).

With several server processes (``jpal serve --workers N``) each has its own runner: a run goes
to the process that received its launch, so up to N runs may go on at once, while the limit on
waiting or running runs counts all processes. Status and progress are in the database, so any
process shows them. Each runner stores its name on its runs and beats (``heartbeat_at``) every
``HEARTBEAT_SECONDS`` while it has runs; an unfinished dashboard run whose process has not beaten
for ``STALE_AFTER_SECONDS`` (it died, or was killed) is marked failed by whichever process next
shows the simulation pages.
"""

from __future__ import annotations

import logging
import math
import os
import secrets
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from queue import SimpleQueue
from typing import TYPE_CHECKING, Any

from sqlalchemy.orm import Session, sessionmaker

from app.core.algorithms import (
    Q_LEARNING,
    SETTING_PROBABILITIES,
    SIMULATED_ALGORITHMS,
    AgentConfig,
    Algorithm,
    AtfqState,
    Setting,
)
from app.db import MAX_SEED
from app.db import simulations as db_runs
from app.db.models import SimulationRun, SimulationTrial, utc_now
from app.errors import Conflict, Invalid, NotFound
from app.services.operations import telemetry

if TYPE_CHECKING:
    from app.core.trial import TrialResult
    from app.services.simulation.batches import SimulationPlan, TrialBackend

DASHBOARD_ALGORITHMS: tuple[str, ...] = tuple(a.value for a in Algorithm)
RUN_ALGORITHMS: tuple[str, ...] = SIMULATED_ALGORITHMS
SETTINGS: tuple[str, ...] = tuple(s.value for s in Setting)
ATFQ_STATES: tuple[str, ...] = tuple(s.value for s in AtfqState)
MAX_DASHBOARD_TRIALS = 5000
MAX_LABEL = 200
MAX_PENDING_DASHBOARD_RUNS = 5
BATCH_SECONDS = 0.5  # commit finished trials at least this often...
BATCH_TRIALS = 100  # ...or when this many are waiting
logger = logging.getLogger(__name__)
ORPHAN_ERROR = "interrupted: the server stopped while this run was queued or running"
HEARTBEAT_SECONDS = 10.0
STALE_AFTER_SECONDS = 60.0


class RunError(Invalid):
    """A run request or operation that cannot be carried out; the message is one line. Raised
    as such for a request that is invalid; the subclasses below are other kinds of failure
    (their kind comes first, so that it is the one the web layer maps)."""


class RunNotFound(NotFound, RunError):
    """No simulation run has this id."""


class RunnerBusy(Conflict, RunError):
    """The dashboard's queue of runs is full."""


Factory = sessionmaker[Session]


@dataclass(frozen=True)
class RunRequest:
    """What to simulate. Probabilities left as None take the setting's values."""

    algorithm: str
    setting: str = Setting.CONSERVATIVE.value
    trials: int = 100
    seed: int = 0
    label: str = ""
    p_btfq: float | None = None
    p_rec: float | None = None
    p_atfq: float | None = None
    numerics: str = "lean-ftz"  # app.core.numerics.DEFAULT_NUMERICS (spelled out: torch loads lazily)
    atfq_state: str = AtfqState.RECORDED.value

    def __post_init__(self) -> None:
        from app.core.numerics import SIMULATION_NUMERICS  # torch: a request is made to be run

        if self.numerics not in SIMULATION_NUMERICS:
            raise RunError(f"numerics must be one of {', '.join(SIMULATION_NUMERICS)}")
        if self.atfq_state not in ATFQ_STATES:
            raise RunError(f"atfq_state must be one of {', '.join(ATFQ_STATES)}")
        if self.algorithm == Q_LEARNING and self.atfq_state != AtfqState.RECORDED.value:
            raise RunError("atfq_state is for the learning agents; Q-learning asks nothing")
        if self.algorithm not in RUN_ALGORITHMS:
            raise RunError(f"algorithm must be one of {', '.join(RUN_ALGORITHMS)}")
        if self.setting not in SETTINGS:
            raise RunError(f"setting must be one of {', '.join(SETTINGS)}")
        if self.trials < 1:
            raise RunError("trials must be at least 1")
        if not 0 <= self.seed <= MAX_SEED:
            raise RunError(f"seed must be within [0, {MAX_SEED}]")
        if len(self.label) > MAX_LABEL:
            raise RunError(f"label must be at most {MAX_LABEL} characters")
        for name in ("p_btfq", "p_rec", "p_atfq"):
            value = getattr(self, name)
            if value is not None and not 0.0 <= value <= 1.0:
                raise RunError(f"{name} must be within [0, 1]")

    def probabilities(self) -> tuple[float, float, float]:
        preset = SETTING_PROBABILITIES[Setting(self.setting)]
        chosen = (self.p_btfq, self.p_rec, self.p_atfq)
        return (
            preset[0] if chosen[0] is None else chosen[0],
            preset[1] if chosen[1] is None else chosen[1],
            preset[2] if chosen[2] is None else chosen[2],
        )


def _integer(text: str, name: str, low: int, high: int) -> int:
    try:
        value = int(text.strip())
    except ValueError:
        raise RunError(f"{name} must be a whole number") from None
    if not low <= value <= high:
        raise RunError(f"{name} must be within [{low}, {high}]")
    return value


def parse_dashboard_form(algorithm: str, setting: str, trials: str, seed: str, label: str) -> RunRequest:
    """A run request from the dashboard's form fields (strings), or ``RunError`` with one line."""
    if algorithm not in DASHBOARD_ALGORITHMS:
        raise RunError(f"algorithm must be one of {', '.join(DASHBOARD_ALGORITHMS)}")
    return RunRequest(
        algorithm=algorithm,
        setting=setting,
        trials=_integer(trials, "trials", 1, MAX_DASHBOARD_TRIALS),
        seed=_integer(seed, "seed", 0, MAX_SEED),
        label=label.strip(),
    )


def create_run(factory: Factory, request: RunRequest, source: str, owner: str | None = None) -> int:
    """A queued run row for ``request`` (run by ``owner``, which beats from now on); returns its id."""
    with factory() as db, db.begin():
        return _add_run(db, request, source, owner, utc_now())


def _add_run(db: Session, request: RunRequest, source: str, owner: str | None, now: datetime) -> int:
    p_btfq, p_rec, p_atfq = request.probabilities()
    run = SimulationRun(
        label=request.label,
        algorithm=request.algorithm,
        setting=request.setting,
        p_btfq=p_btfq,
        p_rec=p_rec,
        p_atfq=p_atfq,
        trials=request.trials,
        seed=request.seed,
        numerics=request.numerics,
        atfq_state=request.atfq_state,
        source=source,
        status="queued",
        trials_done=0,
        owner=owner,
        heartbeat_at=now if owner else None,
    )
    return db_runs.add_run(db, run).id


def plan_of(run: SimulationRun) -> SimulationPlan:
    """The simulation a run row describes."""
    from app.services.simulation.batches import SimulationPlan  # torch: not for reading stored runs

    agent = None
    if run.algorithm != Q_LEARNING:
        agent = AgentConfig.for_algorithm(
            run.algorithm,
            run.setting,
            p_btfq=run.p_btfq,
            p_rec=run.p_rec,
            p_atfq=run.p_atfq,
            atfq_state=run.atfq_state,
        )
    return SimulationPlan(agent=agent, trials=run.trials, seed=run.seed, numerics=run.numerics)


class _TrialRecorder:
    """Buffers finished trials and commits them in batches (by time or by count)."""

    def __init__(self, factory: Factory, run_id: int) -> None:
        self._factory = factory
        self._run_id = run_id
        self._pending: list[SimulationTrial] = []
        self._last_flush = time.monotonic()

    def add(self, result: TrialResult) -> None:
        self._pending.append(
            SimulationTrial(
                run_id=self._run_id,
                trial_index=result.index,
                optimal_found=result.optimal_found,
                counters=result.counters.as_dict(),
                seconds=result.seconds,
            )
        )
        if len(self._pending) >= BATCH_TRIALS or time.monotonic() - self._last_flush >= BATCH_SECONDS:
            self.flush()

    def flush(self) -> None:
        if self._pending:
            with self._factory() as db, db.begin():
                db_runs.add_trials(db, self._run_id, self._pending)
            self._pending = []
        self._last_flush = time.monotonic()


def _start(factory: Factory, run_id: int) -> SimulationPlan:
    with factory() as db, db.begin():
        run = db_runs.run_by_id(db, run_id, lock=True)
        if run is None:
            raise RunNotFound(f"no simulation run {run_id}")
        if run.status != "queued":
            raise RunError(f"simulation run {run_id} is {run.status}, not queued")
        run.status = "running"
        # The signature of the process that runs the trials here. A Ray run's tasks may run on
        # other machines; this is its driver's signature (the tasks do not report theirs).
        run.machine = _machine_slug()
        return plan_of(run)


def _machine_slug() -> str:
    from app.core.machine import machine_signature  # torch: only where trials are run

    return machine_signature().slug


def _finish(factory: Factory, run_id: int, status: str, seconds: float, error: str | None = None) -> None:
    with factory() as db, db.begin():
        run = db_runs.run_by_id(db, run_id)
        if run is not None:
            run.status, run.seconds, run.error, run.finished_at = status, seconds, error, utc_now()


def _one_line(error: BaseException) -> str:
    text = " ".join(str(error).split()) or type(error).__name__
    return f"{type(error).__name__}: {text}"[:1000]


def execute_run(
    factory: Factory,
    run_id: int,
    workers: int = 1,
    on_trial_done: Callable[[TrialResult], None] | None = None,
    backend: TrialBackend | None = None,
) -> list[TrialResult]:
    """Run a queued run's trials (on ``backend``, by default ``workers`` local processes), storing
    each; the run ends finished, or failed (and re-raises)."""
    plan = _start(factory, run_id)
    recorder = _TrialRecorder(factory, run_id)
    started = time.perf_counter()

    def done(result: TrialResult) -> None:
        recorder.add(result)
        if on_trial_done:
            on_trial_done(result)

    try:
        if backend is None:
            from app.services.simulation.batches import run_simulation

            results = run_simulation(plan, workers, on_trial_done=done)
        else:
            results = backend.run(plan, on_trial_done=done)
        recorder.flush()
    except BaseException as error:  # also Ctrl-C: the row must not stay "running"
        _finish(factory, run_id, "failed", time.perf_counter() - started, _one_line(error))
        telemetry.run_failed(run_id, _one_line(error))
        raise
    _finish(factory, run_id, "finished", time.perf_counter() - started)
    return results


def progress_json(run: SimulationRun) -> dict[str, Any]:
    """What the dashboard polls: status and how many trials are done."""
    return {
        "id": run.id,
        "label": run.label,
        "algorithm": run.algorithm,
        "status": run.status,
        "trials": run.trials,
        "trials_done": run.trials_done,
        "fraction": run.trials_done / run.trials if run.trials else 0.0,
        "error": run.error,
        "seconds": run.seconds,
    }


def get_run(factory: Factory, run_id: int) -> SimulationRun:
    with factory() as db:
        run = db_runs.run_by_id(db, run_id)
    if run is None:
        raise RunNotFound(f"no simulation run {run_id}")
    return run


def recent_runs(factory: Factory, limit: int = 200) -> list[SimulationRun]:
    with factory() as db:
        return list(db_runs.recent_runs(db, limit))


def runs_with_trials(factory: Factory, run_ids: Sequence[int]) -> tuple[list[SimulationRun], list[SimulationTrial]]:
    """The runs (all must exist) and their trials."""
    with factory() as db:
        runs = list(db_runs.runs_by_ids(db, set(run_ids)))
        missing = sorted(set(run_ids) - {run.id for run in runs})
        if missing:
            raise RunNotFound(f"no simulation run {', '.join(str(i) for i in missing)}")
        trials = list(db_runs.trials_of(db, [run.id for run in runs]))
    return runs, trials


def run_group_name(run: SimulationRun, by: str) -> str:
    """The group a run's trials belong to: its algorithm, or the run itself."""
    if by == "algorithm":
        return run.algorithm
    return f"#{run.id} {run.algorithm} ({run.setting})" + (f" {run.label}" if run.label else "")


def _group_order(runs: Sequence[SimulationRun], by: str) -> list[str]:
    if by != "algorithm":
        return [run_group_name(run, by) for run in runs]
    present = {run.algorithm for run in runs}
    return [a for a in RUN_ALGORITHMS if a in present] + sorted(present - set(RUN_ALGORITHMS))


def trial_groups(
    runs: Sequence[SimulationRun], trials: Sequence[SimulationTrial], by: str = "algorithm"
) -> tuple[dict[str, list[dict[str, int]]], dict[str, int]]:
    """The counters of the trials that found the optimal policy, per group (as the paper's
    statistics), and how many trials per group did not."""
    order = _group_order(runs, by)
    optimal: dict[str, list[dict[str, int]]] = {name: [] for name in order}
    not_optimal = dict.fromkeys(order, 0)
    group_of = {run.id: run_group_name(run, by) for run in runs}
    for trial in trials:
        name = group_of[trial.run_id]
        if trial.optimal_found:
            optimal[name].append(trial.counters)
        else:
            not_optimal[name] += 1
    return optimal, not_optimal


def _process_name() -> str:
    """A name for this server process, different from every other one's (host, pid, random)."""
    return f"{socket.gethostname()[:40]}:{os.getpid()}:{secrets.token_hex(4)}"


class DashboardRunner:
    """Runs dashboard-launched runs one after another in one background thread (one torch
    thread, one worker), so the server keeps answering, and beats for them in another. Runs left
    queued or running by a process that stopped beating are marked failed by ``fail_orphans``."""

    def __init__(
        self,
        factory: Factory,
        max_pending: int = MAX_PENDING_DASHBOARD_RUNS,
        clock: Callable[[], datetime] = utc_now,
        heartbeat_seconds: float = HEARTBEAT_SECONDS,
    ) -> None:
        self._factory = factory
        self._max_pending = max_pending
        self._clock = clock
        self._heartbeat_seconds = heartbeat_seconds
        self.owner = _process_name()
        self._queue: SimpleQueue[int] = SimpleQueue()
        self._owned: set[int] = set()  # queued or running here
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._beating: threading.Thread | None = None
        self._last_reap = -math.inf

    def launch(self, request: RunRequest) -> int:
        """Store a queued run and start it (or queue it behind the running one); returns its id."""
        with self._lock:
            with self._factory() as db, db.begin():
                pending = db_runs.live_unfinished_runs(db, "dashboard", self._stale_before())
                if pending >= self._max_pending:
                    raise RunnerBusy(
                        f"{pending} simulation runs are already running or queued; wait for one to finish and try again"
                    )
                run_id = _add_run(db, request, "dashboard", self.owner, self._clock())
            self._owned.add(run_id)
            self._queue.put(run_id)
            if self._thread is None:
                self._thread = threading.Thread(target=self._work, name="simulation-runner", daemon=True)
                self._thread.start()
            if self._beating is None:
                self._beating = threading.Thread(target=self._beat, name="simulation-heartbeat", daemon=True)
                self._beating.start()
        return run_id

    def pending(self) -> int:
        """How many dashboard runs are running or waiting, in every server process."""
        with self._factory() as db:
            return db_runs.live_unfinished_runs(db, "dashboard", self._stale_before())

    def fail_orphans(self) -> int:
        """Mark unfinished dashboard runs that are not ours and whose process stopped beating as failed."""
        with self._lock:
            owned = set(self._owned)
        with self._factory() as db, db.begin():
            return db_runs.fail_orphaned_runs(db, "dashboard", owned, ORPHAN_ERROR, self._stale_before())

    def fail_stale_runs(self) -> int:
        """``fail_orphans``, at most once per heartbeat period (the pages call it on every view)."""
        now = time.monotonic()
        with self._lock:
            if now - self._last_reap < self._heartbeat_seconds:
                return 0
            self._last_reap = now
        return self.fail_orphans()

    def _stale_before(self) -> datetime:
        return self._clock() - timedelta(seconds=STALE_AFTER_SECONDS)

    def _beat(self) -> None:
        """Tell the other processes that our runs are alive, while we have any."""
        while True:
            with self._lock:
                owned = set(self._owned)
                if not owned:
                    self._beating = None
                    return
            try:
                with self._factory() as db, db.begin():
                    db_runs.beat(db, owned, self._clock())
            except Exception:  # a busy database: the next beat comes well before the runs go stale
                logger.exception("simulation heartbeat failed")
            time.sleep(self._heartbeat_seconds)

    def _next(self) -> int | None:
        with self._lock:
            if self._queue.empty():
                self._thread = None
                return None
            return self._queue.get()

    def _work(self) -> None:
        import torch

        torch.set_num_threads(1)
        while (run_id := self._next()) is not None:
            try:
                execute_run(self._factory, run_id, workers=1)
            except Exception:  # the error is stored on the run row; the thread goes on with the next run
                logger.exception("simulation run %s failed", run_id)
            finally:
                with self._lock:
                    self._owned.discard(run_id)


def run_and_store(
    database_url: str,
    request: RunRequest,
    workers: int = 1,
    on_trial_done: Callable[[TrialResult], None] | None = None,
    backend: TrialBackend | None = None,
) -> tuple[int, list[TrialResult]]:
    """``jpal simulate --save``: migrate the database, store a run of ``request`` and run it there
    (on ``backend``, by default ``workers`` local processes)."""
    from app.db.engine import make_engine, make_session_factory
    from app.db.migrate import upgrade_to_head

    upgrade_to_head(database_url)
    engine = make_engine(database_url)
    try:
        factory = make_session_factory(engine)
        run_id = create_run(factory, request, source="cli")
        return run_id, execute_run(factory, run_id, workers, on_trial_done, backend)
    finally:
        engine.dispose()
