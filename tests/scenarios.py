"""Scenarios chosen by their property on the machine the tests run on, not by a seed that
happened to have it where a test was written.

A trial's path (how many episodes, when the snapshots fall) is deterministic on one machine but
depends on the bits of the CPU's kernels (app.core.machine), so a seed that gave a session of
several episodes on one CPU can give a two-episode session on another. These searches play the
simulated human in the core, from a preferred seed upwards, and fail loudly if no seed in the
range has the property.
"""

from __future__ import annotations

import functools

from app.core.agent import Agent
from app.core.algorithms import AgentConfig
from app.core.gridworld import DEFAULT_MAP
from app.core.numerics import NUMERICS, Speedups
from app.core.oracle import simulated_human_for
from app.core.randomness import TrialRandomness
from app.core.snapshot import at_episode_gate

SEARCHED_SEEDS = 60


def _agent(algorithm: str, seed: int, speedups: Speedups) -> Agent:
    return Agent(AgentConfig.for_algorithm(algorithm), TrialRandomness.for_trial(seed), DEFAULT_MAP, speedups=speedups)


def _gates(algorithm: str, seed: int, speedups: Speedups, answers: int | None) -> list[tuple[int, int]]:
    """(answers, epochs) at each episode gate after the first answer, up to ``answers`` answers
    (the whole trial with None), and (answers, -1) last if the trial ended within them."""
    human, agent, gates = simulated_human_for(DEFAULT_MAP), _agent(algorithm, seed, speedups), []
    while agent.pending is not None and (answers is None or agent.answers_received < answers):
        agent.answer(human.answer(agent.pending))
        if agent.pending is not None and at_episode_gate(agent):
            gates.append((agent.answers_received, agent.policy.epochs_run))
    if agent.pending is None:
        gates.append((agent.answers_received, -1))
    return gates


def _first_seed(preferred: int, has_property, what: str) -> int:
    for seed in range(preferred, preferred + SEARCHED_SEEDS):
        if has_property(seed):
            return seed
    raise AssertionError(f"no seed in {preferred}..{preferred + SEARCHED_SEEDS - 1} gives {what} on this machine")


@functools.cache
def seed_with_episode_gates(algorithm: str, speedups_name: str, gates: int, preferred: int) -> int:
    """A seed whose whole trial stops at ``gates`` or more episode gates after answers began."""
    speedups = NUMERICS[speedups_name]

    def has(seed: int) -> bool:
        return sum(epochs >= 0 for _, epochs in _gates(algorithm, seed, speedups, None)) >= gates

    return _first_seed(preferred, has, f"a {algorithm} trial of {gates}+ episode gates ({speedups_name})")


@functools.cache
def seed_snapshotted_within(algorithm: str, speedups_name: str, answers: int, every_epochs: int, preferred: int) -> int:
    """A seed whose session, played by the simulated human, is still running after ``answers``
    answers and has reached a snapshot gate (an episode gate ``every_epochs`` epochs of training
    or more in) before them, as the session manager's snapshot taker decides."""
    speedups = NUMERICS[speedups_name]

    def has(seed: int) -> bool:
        gates = _gates(algorithm, seed, speedups, answers)
        still_running = all(epochs >= 0 for _, epochs in gates)
        return still_running and any(epochs >= every_epochs for _, epochs in gates)

    return _first_seed(preferred, has, f"a {algorithm} session snapshotted within {answers} answers ({speedups_name})")
