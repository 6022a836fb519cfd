"""Plans started from the dashboard: the form's fields parsed into a ``PlanRequest`` (each bad
value a ``PlanFormError`` naming its field), and ``PlanRunner``, which runs a plan in the
background and stores its progress and result in the ``plan_jobs`` table.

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
import json
import logging
import math
import multiprocessing
import os
import queue
import secrets
import socket
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.core.algorithms import Q_LEARNING, SIMULATED_ALGORITHMS, Setting
from app.db import MAX_SEED
from app.db import plan_jobs as queries
from app.db.models import PlanJob, utc_now
from app.errors import Conflict, Invalid, NotFound
from app.services.planning.model import HumanModel, ModelError, model_from_json
from app.services.planning.plan import PlanRequest, PlanResult
from app.services.planning.pool import PLAN_COUNTERS

Factory = sessionmaker[Session]
logger = logging.getLogger(__name__)

PLAN_ALGORITHMS: tuple[str, ...] = tuple(a for a in SIMULATED_ALGORITHMS if a != Q_LEARNING)
HUMANS: tuple[str, ...] = ("oracle", "study", "json")
MAX_RUNNING_PLANS = 1
MAX_POOL_TRIALS = 2000
MAX_STUDIES = 20_000
MAX_SIZES = 12
MAX_SIZE = 10_000
MAX_MODEL_BYTES = 32_000  # within the server's 64 KiB body limit, with the other fields
HEARTBEAT_SECONDS = 5.0
STALE_AFTER_SECONDS = 60.0
PROGRESS_SECONDS = 0.5  # write the progress at most this often (and on every change of stage)
ORPHAN_ERROR = "interrupted: the server process running this plan stopped"
CHILD_NICENESS = 10  # below the server's own work: answering participants comes first


class PlanFormError(Invalid):
    """A field of the planning form that cannot be used; the message starts with its name."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field


class PlanBusy(Conflict):
    """As many plans as allowed are already running."""


class PlanNotFound(NotFound):
    """No plan of this account has this id."""


@dataclass(frozen=True)
class PlanForm:
    """The planning form's fields as sent (strings; several algorithms and counters)."""

    algorithms: Sequence[str] = ()
    counters: Sequence[str] = ()
    human: str = "oracle"
    study_id: str = ""
    model_json: str = ""
    setting: str = Setting.CONSERVATIVE.value
    answer_check: str = "accept"
    sizes: str = "8,16,32,64,128"
    alpha: str = "0.05"
    target: str = "0.8"
    pool_trials: str = "200"
    studies: str = "1000"
    rate: str = ""
    seed: str = "0"


@dataclass(frozen=True)
class ParsedPlan:
    request: PlanRequest
    rate: float | None
    human: str  # what the page says of the human: "perfect oracle", "fitted from study x", ...


def parse_plan_form(form: PlanForm, model: HumanModel | None, human_label: str) -> ParsedPlan:
    """The plan the form asks for, with the human model already resolved (``human_model_of``)."""
    algorithms = tuple(dict.fromkeys(a.strip().lower() for a in form.algorithms if a.strip()))
    for name in algorithms:
        if name not in PLAN_ALGORITHMS:
            raise PlanFormError("algorithms", f"{name[:40]!r} is not one of {', '.join(PLAN_ALGORITHMS)}")
    if len(algorithms) < 2:
        raise PlanFormError("algorithms", "choose at least two algorithms to compare")
    counters = tuple(dict.fromkeys(c.strip() for c in form.counters if c.strip()))
    if not counters:
        raise PlanFormError("counters", "choose at least one counter")
    for name in counters:
        if name not in PLAN_COUNTERS:
            raise PlanFormError("counters", f"{name[:40]!r} is not one of {', '.join(PLAN_COUNTERS)}")
    if form.setting not in {s.value for s in Setting}:
        raise PlanFormError("setting", f"must be one of {', '.join(s.value for s in Setting)}")
    if form.answer_check not in ("accept", "retry"):
        raise PlanFormError("answer_check", "must be accept or retry")
    if form.answer_check == "retry" and model is None:
        raise PlanFormError("answer_check", "retry needs a human model (the perfect oracle is never refused)")
    if "minutes" in counters and (model is None or not any(k.response_ms for k in model.kinds.values())):
        raise PlanFormError("counters", "the minutes counter needs a human model with response times")
    request = PlanRequest(
        algorithms=algorithms,
        counters=counters,
        sizes=_sizes(form.sizes),
        setting=Setting(form.setting),
        model=model,
        retry=form.answer_check == "retry",
        pool_trials=_whole(form.pool_trials, "pool_trials", 2, MAX_POOL_TRIALS),
        seed=_whole(form.seed, "seed", 0, MAX_SEED),
        alpha=_fraction(form.alpha, "alpha"),
        studies=_whole(form.studies, "studies", 1, MAX_STUDIES),
        target=_fraction(form.target, "target"),
    )
    try:
        request.check()
    except ValueError as error:  # what the fields above do not already catch
        raise PlanFormError("plan", str(error)) from None
    rate = None
    if form.rate.strip():
        rate = _number(form.rate, "rate")
        if rate < 0:
            raise PlanFormError("rate", "must be at least 0")
    return ParsedPlan(request, rate, human_label)


def _whole(text: str, field: str, low: int, high: int) -> int:
    try:
        value = int(text.strip())
    except ValueError:
        raise PlanFormError(field, f"{text.strip()[:40]!r} is not a whole number") from None
    if not low <= value <= high:
        raise PlanFormError(field, f"must be within [{low}, {high}]")
    return value


def _number(text: str, field: str) -> float:
    try:
        value = float(text.strip())
    except ValueError:
        raise PlanFormError(field, f"{text.strip()[:40]!r} is not a number") from None
    if not math.isfinite(value):
        raise PlanFormError(field, "must be a finite number")
    return value


def _fraction(text: str, field: str) -> float:
    value = _number(text, field)
    if not 0.0 < value < 1.0:
        raise PlanFormError(field, f"must be within (0, 1), got {value}")
    return value


def _sizes(text: str) -> tuple[int, ...]:
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items:
        raise PlanFormError("sizes", "give at least one size per arm (e.g. 8,16,32)")
    if len(items) > MAX_SIZES:
        raise PlanFormError("sizes", f"at most {MAX_SIZES} sizes")
    sizes = sorted({_whole(item, "sizes", 2, MAX_SIZE) for item in items})
    if len(sizes) != len(items):
        raise PlanFormError("sizes", "a size is repeated")
    return tuple(sizes)


def human_model_of(form: PlanForm, factory: Factory, uploaded: bytes | None = None) -> tuple[HumanModel | None, str]:
    """The form's human model and how the page names it. The caller has checked that the account
    may read ``form.study_id``'s study."""
    if form.human == "oracle":
        return None, "perfect oracle"
    if form.human == "study":
        return study_model(factory, form.study_id)
    if form.human == "json":
        text = form.model_json
        if uploaded:
            if len(uploaded) > MAX_MODEL_BYTES:
                raise PlanFormError("model_file", f"larger than {MAX_MODEL_BYTES // 1000} KB")
            try:
                text = uploaded.decode("utf-8")
            except UnicodeDecodeError:
                raise PlanFormError("model_file", "not UTF-8 text") from None
        return model_of_text(text), "human model given as JSON"
    raise PlanFormError("human", f"must be one of {', '.join(HUMANS)}")


def study_id_of(text: str) -> int:
    """The study a form names (its id), for the access check and the fit."""
    try:
        study_id = int(text.strip())
    except ValueError:
        raise PlanFormError("study_id", "choose a study") from None
    if study_id < 1:
        raise PlanFormError("study_id", "choose a study")
    return study_id


def study_model(factory: Factory, study_id_text: str) -> tuple[HumanModel, str]:
    """The model of the study's finished sessions, as its analysis page shows it."""
    from app.resources import version
    from app.services.planning.fit import study_human_model

    study_id = study_id_of(study_id_text)
    with factory() as db:
        name = queries.study_name(db, study_id)
    if name is None:
        raise PlanFormError("study_id", f"no study has id {study_id}")
    model = study_human_model(factory, name, version())
    if model is None:
        raise PlanFormError("study_id", f"study {name!r} has no finished sessions to fit a human model from")
    return model, f"human model fitted from study {name!r}"


def model_of_text(text: str) -> HumanModel:
    """A pasted or uploaded model, validated (``PlanFormError`` naming the problem)."""
    if not text.strip():
        raise PlanFormError("model_json", "paste a human model's JSON or choose its file")
    if len(text.encode("utf-8")) > MAX_MODEL_BYTES:
        raise PlanFormError("model_json", f"larger than {MAX_MODEL_BYTES // 1000} KB")
    try:
        document = json.loads(text)
    except json.JSONDecodeError as error:
        raise PlanFormError("model_json", f"not a JSON document ({error})") from None
    try:
        return model_from_json(document)
    except ModelError as error:
        raise PlanFormError("model_json", str(error)) from None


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
