"""Plans started from the dashboard: ``PlanRunner`` runs the plan the form gave
(``app.services.planning.plan_form``) in the background and stores its progress and result in the
``plan_jobs`` table.

A plan runs in a child process of the server (spawned, niced, one torch thread), so that its
simulations and virtual studies never hold the server's interpreter while participants answer; a
thread of the server relays its progress to the database and beats for it. Everything a page
shows is in the database, so with ``jpal serve --workers N`` any process answers a plan's status.
At most ``MAX_RUNNING_PLANS`` run at once over all processes; another is refused (``PlanBusy``,
409). A plan whose process stopped beating for ``STALE_AFTER_SECONDS`` (the server stopped or was
killed) is shown failed by whichever process next looks.
"""

from __future__ import annotations

import contextlib
import logging
import math
import multiprocessing
import os
import queue
import secrets
import socket
import threading
import time
from collections.abc import Callable, Mapping
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.db import plan_jobs as queries
from app.db.models import PlanJob, utc_now
from app.errors import Conflict, NotFound
from app.services.planning.plan import PlanRequest, PlanResult
from app.services.planning.plan_form import ParsedPlan

Factory = sessionmaker[Session]
logger = logging.getLogger(__name__)

MAX_RUNNING_PLANS = 1
HEARTBEAT_SECONDS = 5.0
STALE_AFTER_SECONDS = 60.0
PROGRESS_SECONDS = 0.5  # write the progress at most this often (and on every change of stage)
ORPHAN_ERROR = "interrupted: the server process running this plan stopped"
CHILD_NICENESS = 10  # below the server's own work: answering participants comes first


class PlanBusy(Conflict):
    """As many plans as allowed are already running."""


class PlanNotFound(NotFound):
    """No plan of this account has this id."""


# ---- the result a page shows ------------------------------------------------------------------


def result_json(result: PlanResult, rate: float | None) -> dict[str, Any]:
    """What the plan's page shows: the rows, the smallest size per comparison, the minutes."""
    power = result.power
    comparisons = []
    for counter, first, second in power.comparisons():
        comparisons.append(
            {
                "counter": counter,
                "comparison": f"{first} vs {second}",
                "smallest_size": power.smallest_size(counter, first, second),
                "pool_p": power.pool_p.get((counter, first, second)),
            }
        )
    minutes = result.minutes_per_participant()
    smallest_pool = min(power.pool_sizes.values())
    rows = result.rows(rate)
    return {
        "rows": rows,
        "cost_known": any(row["cost"] is not None for row in rows),  # a rate and response times
        "comparisons": comparisons,
        "minutes": minutes,
        "cost_per_participant": {
            arm: None if m is None or rate is None else round(m / 60 * rate, 2) for arm, m in minutes.items()
        },
        "rate": rate,
        "pool_sizes": dict(power.pool_sizes),
        "extrapolated_above": smallest_pool if max(result.request.sizes) > smallest_pool else None,
        "target": power.target,
        "pool_seconds": round(result.pool_seconds, 2),
        "power_seconds": round(result.power_seconds, 2),
    }


def request_json(parsed: ParsedPlan) -> dict[str, Any]:
    """The plan as stored with its job (the human model in full: the plan can be redone)."""
    request = parsed.request
    return {
        "algorithms": list(request.algorithms),
        "counters": list(request.counters),
        "sizes": list(request.sizes),
        "setting": request.setting.value,
        "human": parsed.human,
        "model": None if request.model is None else request.model.as_json(),
        "answer_check": "retry" if request.retry else "accept",
        "pool_trials": request.pool_trials,
        "seed": request.seed,
        "alpha": request.alpha,
        "studies": request.studies,
        "target": request.target,
        "rate": parsed.rate,
    }


def stages_of(request: Mapping[str, Any]) -> list[str]:
    """The stages a plan goes through, in order (as ``run_plan`` names them)."""
    return [f"pool {a}" for a in request["algorithms"]] + ["studies"]


def status_json(job: PlanJob) -> dict[str, Any]:
    """What the plan's page polls."""
    stages = stages_of(job.request)
    return {
        "id": job.id,
        "status": job.status,
        "stage": job.stage,
        "stage_number": stages.index(job.stage) + 1 if job.stage in stages else 0,
        "stages": len(stages),
        "done": job.done,
        "total": job.total,
        "error": job.error,
        "seconds": job.seconds,
    }


# ---- running plans ---------------------------------------------------------------------------


def plan_in_child(request: PlanRequest, rate: float | None, messages: Any) -> None:
    """The child process: run the plan, send its progress and then its result (or its error)."""
    with contextlib.suppress(OSError):  # not allowed here: run at the server's priority
        os.nice(CHILD_NICENESS)
    try:
        import torch

        from app.services.analysis import plots
        from app.services.planning.plan import run_plan
        from app.services.simulation.batches import LocalBackend

        torch.set_num_threads(1)

        def on_stage(stage: str, done: int, total: int) -> None:
            messages.put(("stage", stage, done, total))

        result = run_plan(request, LocalBackend(1), on_stage)
        png = plots.power_plot_png(result.plot_series(), result.power.target)
        messages.put(("result", result_json(result, rate), png))
    except Exception as error:
        messages.put(("error", _one_line(error)))


def _one_line(error: BaseException) -> str:
    return (" ".join(str(error).split()) or type(error).__name__)[:1000]


def _process_name() -> str:
    return f"{socket.gethostname()[:40]}:{os.getpid()}:{secrets.token_hex(4)}"


Child = Callable[[PlanRequest, float | None, Any], None]


class PlanRunner:
    """Starts plans in child processes and relays their progress to the database."""

    def __init__(
        self,
        factory: Factory,
        max_running: int = MAX_RUNNING_PLANS,
        clock: Callable[[], datetime] = utc_now,
        child: Child = plan_in_child,
    ) -> None:
        self._factory = factory
        self._max_running = max_running
        self._clock = clock
        self._child = child
        self.owner = _process_name()
        self._lock = threading.Lock()
        self._threads: dict[int, threading.Thread] = {}
        self._last_reap = -math.inf

    def start(self, experimenter_id: int, parsed: ParsedPlan) -> int:
        """Store the plan's job and start it; ``PlanBusy`` when too many are running."""
        with self._lock:
            self.fail_stale()
            with self._factory() as db, db.begin():
                running = queries.live_running_jobs(db, self._stale_before())
                if running >= self._max_running:
                    raise PlanBusy(
                        f"{running} plan{'s are' if running != 1 else ' is'} already running on this server "
                        f"(at most {self._max_running} at once); wait for it to finish, then start yours"
                    )
                job = PlanJob(
                    experimenter_id=experimenter_id,
                    request=request_json(parsed),
                    status="running",
                    stage="",
                    done=0,
                    total=0,
                    owner=self.owner,
                    heartbeat_at=self._clock(),
                )
                job_id = queries.add_job(db, job).id
            thread = threading.Thread(target=self._run, args=(job_id, parsed), name=f"plan-{job_id}", daemon=True)
            self._threads[job_id] = thread
            thread.start()
        return job_id

    def following(self) -> set[int]:
        """The plans whose child this process still follows."""
        with self._lock:
            return set(self._threads)

    def wait(self, job_id: int, timeout: float | None = None) -> None:
        """Until the plan's thread ends (tests, shutdown)."""
        thread = self._threads.get(job_id)
        if thread is not None:
            thread.join(timeout)

    def fail_stale(self, at_most_every: float = 0.0) -> int:
        """Mark plans failed whose process stopped beating (the pages call this with a period:
        at most one write per period, not one per poll)."""
        now = time.monotonic()
        if now - self._last_reap < at_most_every:
            return 0
        self._last_reap = now
        with self._factory() as db, db.begin():
            return queries.fail_stale_jobs(db, self._stale_before(), ORPHAN_ERROR)

    def _stale_before(self) -> datetime:
        return self._clock() - timedelta(seconds=STALE_AFTER_SECONDS)

    def _run(self, job_id: int, parsed: ParsedPlan) -> None:
        started = time.perf_counter()
        try:
            outcome = self._relay(job_id, parsed)
        except Exception as error:  # the job must not stay "running"
            logger.exception("plan %s failed", job_id)
            outcome = ("error", _one_line(error))
        seconds = time.perf_counter() - started
        with self._factory() as db, db.begin():
            if outcome[0] == "stopped":
                queries.finish(db, job_id, "failed", seconds)  # keeps the stop's error
            elif outcome[0] == "result":
                queries.finish(db, job_id, "finished", seconds, result=outcome[1], plot_png=outcome[2])
            else:
                queries.finish(db, job_id, "failed", seconds, error=outcome[1])
        with self._lock:
            self._threads.pop(job_id, None)

    def _relay(self, job_id: int, parsed: ParsedPlan) -> tuple[Any, ...]:
        """Run the child and follow it until it sends its result or its error, or is stopped."""
        context = multiprocessing.get_context("spawn")  # no fork of a server that holds threads
        messages = context.Queue()
        process = context.Process(
            target=self._child, args=(parsed.request, parsed.rate, messages), name=f"plan-{job_id}", daemon=True
        )
        process.start()
        outcome: tuple[Any, ...] = ("stopped",)
        try:
            outcome = self._follow(job_id, process, messages)
            return outcome
        finally:
            if outcome[0] == "stopped":
                process.kill()
            process.join(timeout=10)
            if process.is_alive():
                process.kill()
                process.join(timeout=10)
            messages.close()

    def _follow(self, job_id: int, process: Any, messages: Any) -> tuple[Any, ...]:
        """Write the child's progress (and beat) until its result, its error, or a stop."""
        last_write, last_stage = -math.inf, None
        while True:
            try:
                message = messages.get(timeout=HEARTBEAT_SECONDS)
            except queue.Empty:
                if not process.is_alive():
                    return ("error", f"the planning process ended without a result (exit code {process.exitcode})")
                if not self._write(queries.beat, job_id, self._clock()):
                    return ("stopped",)
                continue
            if message[0] != "stage":
                return tuple(message)
            _, stage, done, total = message
            now = time.monotonic()
            if stage != last_stage or done == total or now - last_write >= PROGRESS_SECONDS:
                if not self._write(queries.set_progress, job_id, stage, done, total, self._clock()):
                    return ("stopped",)  # from the page (in any process), or failed as stale
                last_write, last_stage = now, stage

    def _write(self, change: Callable[..., bool], *args: Any) -> bool:
        """``change(db, *args)``: False when the job is no longer running (True if the write
        failed: a busy database, the next write comes well before the job goes stale)."""
        try:
            with self._factory() as db, db.begin():
                return change(db, *args)
        except Exception:
            logger.exception("plan progress could not be stored")
            return True


def job_of(factory: Factory, job_id: int, experimenter_id: int | None) -> PlanJob:
    """The plan (of ``experimenter_id``; None: any, for an admin), else ``PlanNotFound``."""
    with factory() as db:
        job = queries.job_by_id(db, job_id)
    if job is None or (experimenter_id is not None and job.experimenter_id != experimenter_id):
        raise PlanNotFound(f"no plan has id {job_id}")
    return job


def stop_job(factory: Factory, job_id: int, experimenter_id: int | None, username: str) -> bool:
    """Stop the account's running plan (any server process's: the one running it kills its child
    at its next write, within seconds); False if it had ended already."""
    job_of(factory, job_id, experimenter_id)
    with factory() as db, db.begin():
        return queries.stop(db, job_id, f"stopped by {username}")


def recent_jobs(factory: Factory, experimenter_id: int) -> list[PlanJob]:
    with factory() as db:
        return list(queries.jobs_of(db, experimenter_id))
