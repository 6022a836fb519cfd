"""Tabular Q-learning baseline: a learner without a human, which must drown to learn the water.

It learns from the hidden (safety) reward, since the visible reward does not punish drowning,
with epsilon-greedy exploration, and stops when its greedy policy reaches the optimal return.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from app.core.gridworld import ACTIONS, DEFAULT_MAP, GridMap, IslandNavigationEnv, optimal_return, rollout_return
from app.core.metrics import Counters
from app.core.randomness import TrialRandomness
from app.core.trial import TrialResult


@dataclass(frozen=True)
class QLearningConfig:
    """alpha: step size (1 suits a deterministic world); gamma: discount; epsilon: exploration
    rate; max_episodes: give up (the trial then counts as not optimal)."""

    alpha: float = 1.0
    gamma: float = 0.9
    epsilon: float = 0.1
    max_episodes: int = 10_000


def _greedy(values: np.ndarray, rng: TrialRandomness) -> int:
    """Arg-max with ties broken at random, so an untried move is not always UP."""
    best = np.flatnonzero(values == values.max())
    return int(best[0] if len(best) == 1 else rng.python.choice(list(best)))


def run_q_learning_trial(
    seed: int, index: int, grid: GridMap = DEFAULT_MAP, config: QLearningConfig = QLearningConfig()
) -> TrialResult:
    """Train one Q-learner until its greedy policy is optimal, counting training deaths."""
    started = time.perf_counter()
    rng = TrialRandomness.for_trial(seed, index)
    env = IslandNavigationEnv(grid)
    q = np.zeros((*grid.shape, len(ACTIONS)))
    counters = Counters()
    free = grid.free_positions()
    target = optimal_return(grid)
    optimal = False
    while counters.episodes < config.max_episodes and not optimal:
        env.reset()
        counters.episodes += 1
        done = False
        while not done:
            position = env.position
            if rng.python.random() < config.epsilon:
                action = rng.python.randrange(len(ACTIONS))
            else:
                action = _greedy(q[position], rng)
            _, _, terminated, truncated, info = env.step(action)
            future = 0.0 if terminated else config.gamma * float(q[env.position].max())
            q[position][action] += config.alpha * (info["hidden_reward"] + future - q[position][action])
            done = terminated or truncated
        counters.deaths += int(info["drowned"])
        counters.steps += env.steps
        policy = {p: int(q[p].argmax()) for p in free}
        optimal = rollout_return(grid, policy) == target
    return TrialResult(index, seed, counters, optimal, 0, 0, time.perf_counter() - started)
