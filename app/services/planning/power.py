"""Power by simulation: many virtual studies resampled from the pools, each tested as the analysis
page tests a study (Kruskal-Wallis across the arms; with more than two arms, Dunn's test with the
Holm adjustment between each pair, a pair counting as found when both reject at alpha).

The pools are simulated once; a virtual study of size n draws n trials per arm with replacement
from its arm's pool. The power is then that of arms distributed exactly as the pools are: its
interval (Wilson, 95 %) covers the resampling error of the finite number of virtual studies, not
the pools' own sampling error, which is that of a study of the pool's size. Sizes up to the pool
size are what the pool supports; beyond it the answer rests on the pool's effect being the true
one (the plan says so and reports the pools' own p-value).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from itertools import combinations

import numpy as np

from app.services.planning.pool import PLAN_COUNTERS, Row
from app.services.planning.proportions import wilson_interval

DEFAULT_SIZES = (8, 16, 32, 64, 128)
DEFAULT_STUDIES = 1000
DEFAULT_TARGET = 0.8
MAX_STUDIES = 100_000
OnProgress = Callable[[int, int], None]


@dataclass(frozen=True)
class PowerPoint:
    """One (counter, comparison, size): how many of ``studies`` virtual studies found the difference."""

    counter: str
    first: str
    second: str
    size: int
    found: int
    studies: int

    @property
    def power(self) -> float:
        return self.found / self.studies

    @property
    def interval(self) -> tuple[float, float]:
        return wilson_interval(self.found, self.studies)

    @property
    def comparison(self) -> str:
        return f"{self.first} vs {self.second}"


@dataclass(frozen=True)
class PowerPlan:
    points: tuple[PowerPoint, ...]
    alpha: float
    target: float
    pool_sizes: Mapping[str, int]
    pool_p: Mapping[tuple[str, str, str], float | None]  # (counter, first, second) -> the pools' own p

    def smallest_size(self, counter: str, first: str, second: str) -> int | None:
        """The smallest candidate size whose power reaches the target (None: none does)."""
        for point in sorted(self.points, key=lambda p: p.size):
            if (point.counter, point.first, point.second) == (counter, first, second) and point.power >= self.target:
                return point.size
        return None

    def comparisons(self) -> list[tuple[str, str, str]]:
        seen: dict[tuple[str, str, str], None] = {}
        for point in self.points:
            seen[(point.counter, point.first, point.second)] = None
        return list(seen)


def check_request(counters: Sequence[str], sizes: Sequence[int], alpha: float, studies: int, target: float) -> None:
    """ValueError with one line for a request the plan cannot answer."""
    for counter in counters:
        if counter not in PLAN_COUNTERS:
            raise ValueError(f"unknown counter {counter!r} (one of {', '.join(PLAN_COUNTERS)})")
    if not sizes:
        raise ValueError("give at least one size per arm")
    for size in sizes:
        if size <= 1:
            raise ValueError(f"size {size} per arm is too small: a test needs at least 2 per arm")
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must be within (0, 1), got {alpha}")
    if not 0.0 < target < 1.0:
        raise ValueError(f"target power must be within (0, 1), got {target}")
    if not 1 <= studies <= MAX_STUDIES:
        raise ValueError(f"virtual studies must be between 1 and {MAX_STUDIES}, got {studies}")


def values_of(rows: Sequence[Row], counter: str) -> np.ndarray:
    values = [row.get(counter) for row in rows]
    if any(not isinstance(v, int | float) or isinstance(v, bool) for v in values):
        raise ValueError(f"the pool has no {counter!r} for every trial (minutes need a model with response times)")
    return np.asarray(values, dtype=np.float64)


def plan_power(
    pools: Mapping[str, Sequence[Row]],
    counters: Sequence[str],
    sizes: Sequence[int],
    generator: np.random.Generator,
    alpha: float = 0.05,
    studies: int = DEFAULT_STUDIES,
    target: float = DEFAULT_TARGET,
    on_progress: OnProgress | None = None,
) -> PowerPlan:
    """The power of every pairwise comparison of the pools' arms, per counter and size."""
    check_request(counters, sizes, alpha, studies, target)
    arms = list(pools)
    if len(arms) < 2:
        raise ValueError("a plan compares at least two algorithms")
    values = {counter: [values_of(pools[arm], counter) for arm in arms] for counter in counters}
    pairs = list(combinations(range(len(arms)), 2))
    found = {(counter, pair, size): 0 for counter in counters for pair in pairs for size in sizes}
    total, done = len(sizes) * studies, 0
    for size in sizes:
        for _ in range(studies):
            draws = [generator.integers(0, len(pools[arm]), size) for arm in arms]
            for counter in counters:
                samples = [values[counter][a][draw] for a, draw in enumerate(draws)]
                for pair in found_pairs(samples, alpha):
                    found[(counter, pair, size)] += 1
            done += 1
            if on_progress is not None and (done % 50 == 0 or done == total):
                on_progress(done, total)
    points = tuple(
        PowerPoint(counter, arms[i], arms[j], size, found[(counter, (i, j), size)], studies)
        for counter in counters
        for (i, j) in pairs
        for size in sizes
    )
    pool_p = {}
    for counter in counters:
        p_values = pairwise_p(values[counter])
        for i, j in pairs:
            pool_p[(counter, arms[i], arms[j])] = p_values.get((i, j))
    return PowerPlan(points, alpha, target, {arm: len(rows) for arm, rows in pools.items()}, pool_p)


def found_pairs(samples: Sequence[np.ndarray], alpha: float) -> list[tuple[int, int]]:
    """The pairs of arms a study with these samples finds different at ``alpha``."""
    return [pair for pair, p in pairwise_p(samples).items() if p is not None and p < alpha]


def pairwise_p(samples: Sequence[np.ndarray]) -> dict[tuple[int, int], float | None]:
    """Each pair's p-value as the analysis page judges it: Kruskal-Wallis's for two arms (Dunn's
    test of two arms is the same test); for more, the larger of Kruskal-Wallis's and the pair's
    Dunn/Holm p-value (a pair is found when both reject). None: all values identical."""
    pooled = np.concatenate(samples)
    pairs = list(combinations(range(len(samples)), 2))
    if np.all(pooled == pooled[0]):
        return dict.fromkeys(pairs)  # all values identical: not applicable, nothing found
    ranks, tie_sum = _ranks(pooled)
    n = len(pooled)
    sizes = [len(s) for s in samples]
    bounds = np.cumsum([0, *sizes])
    mean_ranks = [float(ranks[bounds[k] : bounds[k + 1]].mean()) for k in range(len(samples))]
    kw_p = kruskal_p(mean_ranks, sizes, n, tie_sum)
    if len(samples) == 2:
        return {(0, 1): kw_p}
    holm = dict(zip(pairs, holm_adjusted([dunn_p(mean_ranks, sizes, n, tie_sum, i, j) for i, j in pairs]), strict=True))
    return {pair: max(kw_p, p) for pair, p in holm.items()}


def _ranks(values: np.ndarray) -> tuple[np.ndarray, float]:
    """Mid-ranks (1-based) and the sum of t^3 - t over groups of tied values."""
    from scipy.stats import rankdata

    _, counts = np.unique(values, return_counts=True)
    return rankdata(values), float(np.sum(counts.astype(np.float64) ** 3 - counts))


def kruskal_p(mean_ranks: Sequence[float], sizes: Sequence[int], n: int, tie_sum: float) -> float:
    """Kruskal-Wallis's tie-corrected H and its chi-square p-value (as scipy.stats.kruskal)."""
    from scipy.stats import chi2

    h = 12.0 / (n * (n + 1)) * sum(size * (r - (n + 1) / 2) ** 2 for r, size in zip(mean_ranks, sizes, strict=True))
    h /= 1 - tie_sum / (n**3 - n)
    return float(chi2.sf(h, len(sizes) - 1))


def dunn_p(mean_ranks: Sequence[float], sizes: Sequence[int], n: int, tie_sum: float, i: int, j: int) -> float:
    """Dunn's two-sided p-value between arms i and j (as scikit_posthocs.posthoc_dunn)."""
    from scipy.stats import norm

    variance = (n * (n + 1) / 12 - tie_sum / (12 * (n - 1))) * (1 / sizes[i] + 1 / sizes[j])
    z = abs(mean_ranks[i] - mean_ranks[j]) / math.sqrt(variance)
    return float(2 * norm.sf(z))


def holm_adjusted(p_values: Sequence[float]) -> list[float]:
    """Holm-Bonferroni adjusted p-values, in the order given."""
    m = len(p_values)
    order = sorted(range(m), key=lambda k: p_values[k])
    adjusted = [0.0] * m
    running = 0.0
    for rank, k in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p_values[k]))
        adjusted[k] = running
    return adjusted
