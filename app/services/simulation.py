"""Batches of simulated-human trials, in this process or in a pool of worker processes.

Each trial's randomness derives only from (seed, trial index), so the per-trial results are the
same whatever the number of workers (or the backend: ``app.services.ray_backend`` runs them as
Ray tasks); results come back ordered by trial index.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from typing import Protocol

import torch

from app.core.algorithms import AgentConfig
from app.core.gridworld import DEFAULT_MAP, GridMap
from app.core.numerics import NUMERICS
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
    numerics: str = "fast"  # app.core.numerics.NUMERICS: "exact" reproduces the first release bit for bit

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise ValueError("trials must be at least 1")
        if self.seed < 0:
            raise ValueError("seed must be non-negative")
        if self.numerics not in NUMERICS:
            raise ValueError(f"numerics must be one of {', '.join(NUMERICS)}")


def run_one(plan: SimulationPlan, index: int) -> TrialResult:
    if plan.agent is None:
        return run_q_learning_trial(plan.seed, index, plan.grid, plan.q_learning)
    return run_trial(plan.agent, plan.seed, index, plan.grid, NUMERICS[plan.numerics])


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
