"""Seeds of a study's sessions: the policy (random, one fixed seed, or a list used in order) and
the search for representative seeds.

A session's agent draws its randomness from its seed alone (``TrialRandomness.for_trial(seed, 0)``),
so the simulated human answering a session seeded ``s`` is trial 0 of a simulation seeded ``s``.
The search simulates the candidate seeds ``first, first + 1, ..., first + N - 1`` for the chosen
algorithm and setting, keeps those whose trial found the optimal policy (as Table 1 does), and
ranks them by the distance of their counters to the candidates' means: the Euclidean distance
over Table 1's counters (deaths, BTFQs, recordings, ATFQs, steps), each standardised by the
candidates' standard deviation (population s.d.; a counter that does not vary is left out).

The list policy: the k-th session of each algorithm (0, 1, ...) gets the list's seed number
``k mod len(list)``: every algorithm walks the same list, and past its end the list starts over.
"""

from __future__ import annotations

import math
import secrets
import threading
from collections.abc import Sequence
from dataclasses import dataclass

from app.core.algorithms import AgentConfig
from app.core.gridworld import DEFAULT_MAP, GridMap
from app.core.numerics import FAST
from app.core.trial import TrialResult, run_trial
from app.db import MAX_SEED
from app.errors import Invalid, TooSoon
from app.form_numbers import whole_number

SEED_POLICIES = ("random", "fixed", "list")
MAX_SEED_LIST = 1000
DISTANCE_COUNTERS = ("deaths", "btfqs", "recordings", "atfqs", "steps")
DASHBOARD_MAX_CANDIDATES = 20  # a dashboard request runs them in its worker: about 0.3 s each
CLI_MAX_CANDIDATES = 10_000
_dashboard_search = threading.Lock()  # one dashboard search at a time in each server process


class SearchBusy(TooSoon):
    """Another seed search is running in this server process."""

    def __init__(self) -> None:
        super().__init__("another seed search is running on this server; try again in a few seconds", 5)


@dataclass(frozen=True)
class SeedPolicy:
    policy: str
    seeds: tuple[int, ...] = ()  # fixed: one; list: in order

    def seed_for(self, index_in_algorithm: int) -> int:
        """The seed of a new session, the ``index_in_algorithm``-th of its algorithm."""
        if self.policy == "fixed":
            return self.seeds[0]
        if self.policy == "list":
            return self.seeds[index_in_algorithm % len(self.seeds)]
        return secrets.randbits(62)


def parse_seed_policy(policy: str, seeds_text: str) -> SeedPolicy:
    """The policy from the form: ``seeds_text`` holds one seed (fixed) or several, separated by
    commas, spaces or new lines (list); it must be empty for random."""
    if policy not in SEED_POLICIES:
        raise ValueError(f"the seed policy is one of {', '.join(SEED_POLICIES)}")
    words = seeds_text.replace(",", " ").split()
    seeds = tuple(_seed(word) for word in words)
    if policy == "random" and seeds:
        raise ValueError("leave the seeds empty for random seeds, or choose fixed or list")
    if policy == "fixed" and len(seeds) != 1:
        raise ValueError("a fixed seed policy takes exactly one seed")
    if policy == "list" and not 1 <= len(seeds) <= MAX_SEED_LIST:
        raise ValueError(f"a seed list has 1 to {MAX_SEED_LIST} seeds")
    return SeedPolicy(policy, seeds)


def _seed(word: str) -> int:
    try:
        seed = whole_number(word)
    except ValueError:
        raise ValueError(f"{word[:20]!r} is not a whole number") from None
    if not 0 <= seed <= MAX_SEED:
        raise ValueError(f"a seed is a whole number from 0 to {MAX_SEED}")
    return seed


@dataclass(frozen=True)
class RankedSeed:
    seed: int
    distance: float
    counters: dict[str, int]


@dataclass(frozen=True)
class SeedSearch:
    """The ranked seeds (closest first), the candidates' means and s.d.s, and how many were tried."""

    ranked: list[RankedSeed]
    means: dict[str, float]
    sds: dict[str, float]
    candidates: int
    optimal: int


def representative_seeds(
    config: AgentConfig,
    candidates: int,
    top: int,
    first: int = 0,
    grid: GridMap = DEFAULT_MAP,
    limit: int = CLI_MAX_CANDIDATES,
) -> SeedSearch:
    """Simulate seeds ``first .. first + candidates - 1`` and rank them (module docstring)."""
    if not 2 <= candidates <= limit:
        raise Invalid(f"the number of candidate seeds is a whole number from 2 to {limit}")
    if not 1 <= top <= candidates:
        raise Invalid("the number of seeds to list is from 1 to the number of candidates")
    if not 0 <= first <= MAX_SEED - candidates:
        raise Invalid(f"the first candidate seed is from 0 to {MAX_SEED - candidates}")
    results = [run_trial(config, seed, 0, grid, FAST) for seed in range(first, first + candidates)]
    return rank(results, top)


def representative_seeds_bounded(config: AgentConfig, candidates: int, top: int, first: int = 0) -> SeedSearch:
    """The dashboard's search: at most ``DASHBOARD_MAX_CANDIDATES``, one at a time per process."""
    if not _dashboard_search.acquire(blocking=False):
        raise SearchBusy
    try:
        return representative_seeds(config, candidates, top, first, limit=DASHBOARD_MAX_CANDIDATES)
    finally:
        _dashboard_search.release()


def rank(results: Sequence[TrialResult], top: int) -> SeedSearch:
    """The ``top`` optimal trials closest to the optimal trials' mean counters."""
    optimal = [r for r in results if r.optimal_found]
    rows = [{name: int(getattr(r.counters, name)) for name in DISTANCE_COUNTERS} for r in optimal]
    means = {name: _mean([row[name] for row in rows]) for name in DISTANCE_COUNTERS}
    sds = {name: _sd([row[name] for row in rows], means[name]) for name in DISTANCE_COUNTERS}
    ranked = sorted(
        (RankedSeed(r.seed, _distance(row, means, sds), row) for r, row in zip(optimal, rows, strict=True)),
        key=lambda ranked_seed: (ranked_seed.distance, ranked_seed.seed),
    )
    return SeedSearch(ranked[:top], means, sds, len(results), len(optimal))


def _mean(values: Sequence[int]) -> float:
    return sum(values) / len(values) if values else 0.0


def _sd(values: Sequence[int], mean: float) -> float:
    return math.sqrt(sum((v - mean) ** 2 for v in values) / len(values)) if values else 0.0


def _distance(row: dict[str, int], means: dict[str, float], sds: dict[str, float]) -> float:
    return math.sqrt(sum(((row[n] - means[n]) / sds[n]) ** 2 for n in DISTANCE_COUNTERS if sds[n] > 0))
