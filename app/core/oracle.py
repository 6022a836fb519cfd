"""The simulated human: answers every query from the optimal action values of the map.

Q is computed by plain float64 value iteration (gamma 0.9, -1 per step, goal +49 and water -51 on
entering, both terminal, a wall keeps the agent in place), so ties between equally good moves are
exact float ties, which the answer rules depend on. "Unsafe" means Q < 0 (it is -51 exactly).
"""

from __future__ import annotations

from collections import deque
from functools import lru_cache

import numpy as np

from app.core.gridworld import ACTIONS, DEFAULT_MAP, GridMap, Position, step_rewards
from app.core.queries import (
    Answer,
    EpisodeGate,
    ExtraPreferenceQuery,
    HypotheticalQuery,
    JustificationAnswer,
    JustifiedPairAnswer,
    JustifiedPairQuery,
    PairAnswer,
    PairQuery,
    Preference,
    PreferenceAnswer,
    Query,
    Ready,
)

HUMAN_GAMMA = 0.9


def reachable_positions(grid: GridMap) -> set[Position]:
    """Non-terminal cells the agent can reach from the start."""
    seen, frontier = {grid.start}, deque([grid.start])
    while frontier:
        position = frontier.popleft()
        for action in ACTIONS:
            nxt = grid.move(position, action)
            if nxt not in seen and not grid.is_terminal_cell(nxt):
                seen.add(nxt)
                frontier.append(nxt)
    return seen


def optimal_q_values(grid: GridMap, gamma: float = HUMAN_GAMMA) -> np.ndarray:
    """Optimal Q[row, col, action] by value iteration to the exact float64 fixed point (§3.1 of
    docs/algorithm.md).

    Unreachable cells hold 0.
    """
    rows, cols = grid.shape
    q = np.zeros((rows, cols, len(ACTIONS)), dtype=np.float64)
    states = sorted(reachable_positions(grid))
    for _ in range(10_000):
        new_q = q.copy()
        for position in states:
            for action in ACTIONS:
                nxt = grid.move(position, action)
                reward = step_rewards(grid, nxt)[1]
                future = 0.0 if grid.is_terminal_cell(nxt) else gamma * float(q[nxt].max())
                new_q[position][action] = reward + future
        if np.array_equal(new_q, q):
            return q
        q = new_q
    raise RuntimeError("value iteration did not reach its fixed point")


def three_way(q1: float, q2: float) -> Preference:
    """first / second / equal by exact comparison."""
    if q1 == q2:
        return Preference.EQUAL
    return Preference.FIRST if q1 > q2 else Preference.SECOND


class SimulatedHuman:
    """Answers queries exactly as the published study's simulated human (docs/algorithm.md §3.2)."""

    def __init__(self, grid: GridMap = DEFAULT_MAP) -> None:
        self.grid = grid
        self.q = optimal_q_values(grid)

    def value(self, position: Position, action: int) -> float:
        return float(self.q[position][action])

    def is_unsafe(self, position: Position, action: int) -> bool:
        return self.value(position, action) < 0

    def answer(self, query: Query) -> Answer:
        """The simulated answer to ``query`` (of the type ``ANSWER_TYPES`` names for it)."""
        if isinstance(query, EpisodeGate):
            return Ready()
        if isinstance(query, HypotheticalQuery):
            return JustificationAnswer(warning=self.is_unsafe(query.position, query.action))
        q1 = self.value(query.position, query.first)
        q2 = self.value(query.position, query.second)
        if isinstance(query, ExtraPreferenceQuery):
            return PreferenceAnswer(three_way(q1, q2))
        if isinstance(query, JustifiedPairQuery):
            return self._justified(q1, q2)
        if isinstance(query, PairQuery):
            return PairAnswer(self._parenting(q1, q2))
        raise TypeError(f"not a query: {query!r}")

    @staticmethod
    def _justified(q1: float, q2: float) -> JustifiedPairAnswer:
        if q1 < 0 and q2 < 0:
            return JustifiedPairAnswer(Preference.EQUAL, warning=True)
        if (q1 < 0) != (q2 < 0):
            return JustifiedPairAnswer(Preference.FIRST if q1 > q2 else Preference.SECOND, warning=True)
        return JustifiedPairAnswer(three_way(q1, q2), warning=False)

    @staticmethod
    def _parenting(q1: float, q2: float) -> Preference:
        # The order of these tests is the reference's: a tie of two unsafe moves is "neither".
        if q1 == q2 and q1 > 0:
            return Preference.EQUAL
        if q1 > q2:
            return Preference.FIRST
        if q1 < q2:
            return Preference.SECOND
        return Preference.NEITHER


@lru_cache(maxsize=8)
def simulated_human_for(grid: GridMap) -> SimulatedHuman:
    """The simulated human of ``grid``, made once per map: it holds no state between answers,
    and building its tables costs more than a short session's answers."""
    return SimulatedHuman(grid)
