"""Batches of simulated-human trials, in this process or in a pool of worker processes.

Each trial's randomness derives only from (seed, trial index), so the per-trial results are the
same whatever the number of workers (or the backend: ``app.services.simulation.ray_backend`` runs them as
Ray tasks); results come back ordered by trial index. With the ``batched`` numerics each worker
trains ``lockstep`` trials together (``app.core.lockstep``); a trial's result is the same whatever
that number, the worker count or the trials it shared a batch with.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Protocol

import torch

from app.core.algorithms import AgentConfig
from app.core.fallible_human import DepartureRates
from app.core.gridworld import DEFAULT_MAP, GridMap
from app.core.lockstep import DEFAULT_LOCKSTEP, run_lockstep_trials
from app.core.numerics import BATCHED, DEFAULT_NUMERICS, NUMERICS, SIMULATION_NUMERICS
from app.core.qlearning import QLearningConfig, run_q_learning_trial
from app.core.trial import TrialResult, run_trial

OnTrialDone = Callable[[TrialResult], None]


@dataclass(frozen=True)
class SimulationPlan:
    """What to run: an agent configuration (or None for the Q-learning baseline) and how many."""

    agent: AgentConfig | None
    trials: int
    seed: int
    grid: GridMap = DEFAULT_MAP
    q_learning: QLearningConfig = field(default_factory=QLearningConfig)
    numerics: str = DEFAULT_NUMERICS  # one of app.core.numerics.SIMULATION_NUMERICS ("exact": the first release)
    lockstep: int = DEFAULT_LOCKSTEP  # trials trained together per worker ("batched" numerics only)
    human: DepartureRates | None = None  # None: the perfect oracle; else a fallible human (app.core.fallible_human)
    retry: bool = False  # a departing answer is refused and asked again (a study's answer check "retry")

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise ValueError("trials must be at least 1")
        if self.seed < 0:
            raise ValueError("seed must be non-negative")
        if self.numerics not in SIMULATION_NUMERICS:
            raise ValueError(f"numerics must be one of {', '.join(SIMULATION_NUMERICS)}")
        if self.lockstep < 1:
            raise ValueError("lockstep must be at least 1")
        if self.human is not None and self.agent is None:
            raise ValueError("a human model is for the learning agents; Q-learning asks nothing")
        if self.human is not None and self.numerics == BATCHED:
            raise ValueError("a human model runs with the per-trial numerics (not --lockstep)")

    @property
    def in_lockstep(self) -> bool:
        """Whether the trials train together (the "batched" numerics of a learning agent)."""
        return self.agent is not None and self.numerics == BATCHED


def run_one(plan: SimulationPlan, index: int) -> TrialResult:
    if plan.agent is None:
        return run_q_learning_trial(plan.seed, index, plan.grid, plan.q_learning)
    if plan.numerics == BATCHED:
        return next(run_lockstep_trials(plan.agent, plan.seed, [index], 1, plan.grid))
    return run_trial(plan.agent, plan.seed, index, plan.grid, NUMERICS[plan.numerics], plan.human, plan.retry)


def run_chunk(plan: SimulationPlan, indices: list[int]) -> list[TrialResult]:
    """Trials ``indices`` in lockstep (``plan.lockstep`` at a time), in the order they finish."""
    assert plan.agent is not None
    return list(run_lockstep_trials(plan.agent, plan.seed, indices, plan.lockstep, plan.grid))


def lockstep_chunks(plan: SimulationPlan, workers: int) -> list[list[int]]:
    """The trial indices each lockstep task runs: about four tasks per worker (so that a worker
    done early takes another), each at least ``lockstep`` trials (so that its slots stay full)."""
    size = max(plan.lockstep, -(-plan.trials // (4 * workers)))
    return [list(range(start, min(start + size, plan.trials))) for start in range(0, plan.trials, size)]


def _init_worker() -> None:
    # The networks are tiny: extra intra-op threads only add overhead (and would fight the
    # other workers for the two cores).
    torch.set_num_threads(1)


def run_simulation(
    plan: SimulationPlan,
    workers: int = 1,
    on_trial_done: Callable[[TrialResult], None] | None = None,
) -> list[TrialResult]:
    """All trials of ``plan``, ordered by index; ``on_trial_done`` is called as each finishes."""
    if workers < 1:
        raise ValueError("workers must be at least 1")
    if plan.in_lockstep:
        return _run_in_lockstep(plan, workers, on_trial_done)
    results: list[TrialResult] = []
    if workers == 1:
        _init_worker()
        for index in range(plan.trials):
            results.append(run_one(plan, index))
            if on_trial_done:
                on_trial_done(results[-1])
        return results
    context = multiprocessing.get_context("spawn")  # no fork of a process that holds torch threads
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker) as pool:
        futures = [pool.submit(run_one, plan, index) for index in range(plan.trials)]
        for future in as_completed(futures):
            result = future.result()
            results.append(result)
            if on_trial_done:
                on_trial_done(result)
    return sorted(results, key=lambda r: r.index)


def _run_in_lockstep(plan: SimulationPlan, workers: int, on_trial_done: OnTrialDone | None) -> list[TrialResult]:
    assert plan.agent is not None
    results: list[TrialResult] = []
    if workers == 1:
        _init_worker()
        for result in run_lockstep_trials(plan.agent, plan.seed, range(plan.trials), plan.lockstep, plan.grid):
            results.append(result)
            if on_trial_done:
                on_trial_done(result)
        return sorted(results, key=lambda r: r.index)
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=_init_worker) as pool:
        futures = [pool.submit(run_chunk, plan, chunk) for chunk in lockstep_chunks(plan, workers)]
        for future in as_completed(futures):
            for result in future.result():
                results.append(result)
                if on_trial_done:
                    on_trial_done(result)
    return sorted(results, key=lambda r: r.index)


class TrialBackend(Protocol):
    """Where trials run: this machine (``LocalBackend``) or a Ray cluster (``ray_backend.RayBackend``)."""

    def run(self, plan: SimulationPlan, on_trial_done: OnTrialDone | None = None) -> list[TrialResult]:
        """All trials of ``plan``, ordered by index; ``on_trial_done`` is called as each finishes."""
        ...


@dataclass(frozen=True)
class LocalBackend:
    """This machine: this process (one worker) or a pool of ``workers`` processes."""

    workers: int = 1

    def run(self, plan: SimulationPlan, on_trial_done: OnTrialDone | None = None) -> list[TrialResult]:
        """All trials of ``plan``, ordered by index (``run_simulation``)."""
        return run_simulation(plan, self.workers, on_trial_done)
