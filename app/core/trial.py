"""One trial: a fresh agent trained against the simulated human until its greedy policy is optimal."""

from __future__ import annotations

import time
from dataclasses import dataclass

from app.core.agent import Agent
from app.core.algorithms import AgentConfig
from app.core.fallible_human import DepartureRates, FallibleHuman
from app.core.gridworld import DEFAULT_MAP, GridMap
from app.core.metrics import Counters
from app.core.numerics import FAST, Speedups
from app.core.oracle import SimulatedHuman, simulated_human_for
from app.core.randomness import TrialRandomness, human_generator


@dataclass(frozen=True)
class TrialResult:
    """What one trial counted, whether it found the optimal policy, and how long it took."""

    index: int
    seed: int
    counters: Counters
    optimal_found: bool
    memory_size: int
    answers: int
    seconds: float

    def as_row(self) -> dict[str, object]:
        return {
            "trial": self.index,
            "seed": self.seed,
            "optimal_found": self.optimal_found,
            **self.counters.as_dict(),
            "memory_size": self.memory_size,
            "answers": self.answers,
            "seconds": round(self.seconds, 6),
        }


def run_trial(
    config: AgentConfig,
    seed: int,
    index: int,
    grid: GridMap = DEFAULT_MAP,
    speedups: Speedups = FAST,
    human: DepartureRates | None = None,
    retry: bool = False,
) -> TrialResult:
    """Run trial ``index`` of a run seeded ``seed``; its randomness depends on (seed, index) only.

    ``human`` None is the perfect oracle (the published simulated human); rates make it a
    ``FallibleHuman`` drawing from its own (seed, index) generator, refused and asked again on a
    departure when ``retry`` (a study's answer check "retry")."""
    started = time.perf_counter()
    agent = Agent(config, TrialRandomness.for_trial(seed, index), grid, speedups=speedups)
    answerer = trial_human(grid, seed, index, human, retry)
    while agent.pending is not None:
        agent.answer(answerer.answer(agent.pending))
    return TrialResult(
        index=index,
        seed=seed,
        counters=agent.counters,
        optimal_found=agent.optimal_found,
        memory_size=len(agent.memory),
        answers=agent.answers_received,
        seconds=time.perf_counter() - started,
    )


def trial_human(
    grid: GridMap, seed: int, index: int, human: DepartureRates | None, retry: bool = False
) -> SimulatedHuman | FallibleHuman:
    """Who answers trial ``index``: the oracle, or a fallible human drawing from (seed, index)."""
    if human is None:
        return simulated_human_for(grid)
    return FallibleHuman(human, human_generator(seed, index), grid, retry)
