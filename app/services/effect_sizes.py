"""Effect sizes for the analysis page's tests: epsilon-squared for Kruskal-Wallis and Cliff's
delta for each Dunn pair.

epsilon^2 = H / ((n^2 - 1) / (n + 1)) = H / (n - 1), with n the observations of all groups
(Tomczak & Tomczak 2014). Cliff's delta of groups a and b = (#(x > y) - #(x < y)) / (n_a n_b) over
all pairs x in a, y in b: the probability that a value of a is larger minus that it is smaller
(it equals the rank-biserial correlation). Magnitudes follow Romano et al. (2006): |delta| < 0.147
negligible, < 0.33 small, < 0.474 medium, else large.

95 % confidence intervals come from ``scipy.stats.bootstrap`` (BCa, 2000 resamples; each group
resampled on its own, as the groups are independent samples), seeded by
``app.core.randomness.resampling_generator`` from the effect size, the metric and the pair, so the
dashboard and ``jpal analyse`` give the same interval for the same data. No interval when a group
has fewer than ``MIN_GROUP_FOR_INTERVAL`` values or the bootstrap distribution is degenerate.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from app.services.group_statistics import Groups, MetricComparison, samples_of

MAGNITUDES = ((0.147, "negligible"), (0.33, "small"), (0.474, "medium"))
BOOTSTRAP_RESAMPLES = 2000
# Fewer values than this in a group: no interval. A resample of 2 or 3 values takes only a handful
# of distinct values, and the BCa interval is then an artefact (an end stuck on the estimate).
MIN_GROUP_FOR_INTERVAL = 5
BOOTSTRAP_METHOD = "BCa"
CONFIDENCE_LEVEL = 0.95
Interval = tuple[float, float]


def epsilon_squared(h: float, n: int) -> float | None:
    """epsilon^2 of a Kruskal-Wallis H over ``n`` observations (None for n < 2)."""
    if n < 2 or not math.isfinite(h):
        return None
    return h / ((n * n - 1) / (n + 1))


def cliffs_delta(a: Sequence[float], b: Sequence[float]) -> float | None:
    """Cliff's delta of ``a`` against ``b`` (None if either is empty)."""
    if not a or not b:
        return None
    x = np.asarray(a, dtype=np.float64)[:, None]
    y = np.asarray(b, dtype=np.float64)[None, :]
    larger, smaller = int(np.count_nonzero(x > y)), int(np.count_nonzero(x < y))
    return (larger - smaller) / (x.size * y.size)


def magnitude(delta: float | None) -> str:
    if delta is None:
        return "–"
    size = abs(delta)
    return next((label for limit, label in MAGNITUDES if size < limit), "large")


# ---- bootstrap intervals ----------------------------------------------------------------------


def _delta_of_ranks(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    """Cliff's delta along ``axis`` (vectorised for the bootstrap): 2 U / (n_a n_b) - 1, with U
    the Mann-Whitney statistic of ``a`` from midranks; it equals ``cliffs_delta``."""
    from scipy.stats import rankdata

    n_a, n_b = a.shape[axis], b.shape[axis]
    ranks = rankdata(np.concatenate([a, b], axis=axis), axis=axis)
    u = np.take(ranks, np.arange(n_a), axis=axis).sum(axis=axis) - n_a * (n_a + 1) / 2
    return 2 * u / (n_a * n_b) - 1


def _epsilon_of_groups(*groups: np.ndarray, axis: int = -1) -> np.ndarray:
    """epsilon^2 along ``axis`` (vectorised); a resample whose values are all identical has no
    H (scipy gives NaN) and no separation: it counts as 0."""
    from scipy.stats import kruskal

    n = sum(group.shape[axis] for group in groups)
    with np.errstate(invalid="ignore", divide="ignore"):
        h = kruskal(*groups, axis=axis).statistic
    return np.nan_to_num(np.asarray(h, dtype=np.float64), nan=0.0) / (n - 1)


def _bootstrap(
    samples: tuple[tuple[float, ...], ...], statistic: Callable[..., np.ndarray], key: tuple[str, ...]
) -> Interval | None:
    if any(len(sample) < MIN_GROUP_FOR_INTERVAL for sample in samples):
        return None
    from scipy.stats import bootstrap

    # Imported here: app.core.randomness loads torch, which the statistics need not.
    from app.core.randomness import resampling_generator

    data = tuple(np.asarray(sample, dtype=np.float64) for sample in samples)
    with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
        warnings.simplefilter("ignore")  # a degenerate distribution: NaN, turned into "no interval" below
        result = bootstrap(
            data,
            statistic,
            n_resamples=BOOTSTRAP_RESAMPLES,
            method=BOOTSTRAP_METHOD,
            confidence_level=CONFIDENCE_LEVEL,
            vectorized=True,
            axis=-1,
            rng=resampling_generator(*key),
        )
    low, high = float(result.confidence_interval.low), float(result.confidence_interval.high)
    # NaN: BCa undefined (every resample the same); low == high: no spread to report either
    return (low, high) if math.isfinite(low) and math.isfinite(high) and low < high else None


@lru_cache(maxsize=512)  # the pages of stored runs ask for the same intervals again and again
def _cached_interval(kind: str, samples: tuple[tuple[float, ...], ...], key: tuple[str, ...]) -> Interval | None:
    statistic = _delta_of_ranks if kind == "cliffs_delta" else _epsilon_of_groups
    return _bootstrap(samples, statistic, (kind, *key))


def cliffs_delta_interval(a: Sequence[float], b: Sequence[float], *key: str) -> Interval | None:
    """The 95 % BCa bootstrap interval of Cliff's delta of ``a`` against ``b`` (None: fewer than
    ``MIN_GROUP_FOR_INTERVAL`` values in a group, or a degenerate bootstrap); ``key`` (metric,
    pair) seeds it."""
    return _cached_interval("cliffs_delta", (tuple(a), tuple(b)), key)


def epsilon_squared_interval(samples: Sequence[Sequence[float]], *key: str) -> Interval | None:
    """The 95 % BCa bootstrap interval of epsilon^2 across the groups ``samples`` (None as for
    ``cliffs_delta_interval``); ``key`` (the metric) seeds it."""
    return _cached_interval("epsilon_squared", tuple(tuple(s) for s in samples), key)


# ---- the tables' rows -------------------------------------------------------------------------


@dataclass(frozen=True)
class KruskalRow:
    metric: str
    label: str
    h: float | None
    df: int | None
    p: float | None
    n: int
    epsilon_squared: float | None
    epsilon_squared_ci95_low: float | None
    epsilon_squared_ci95_high: float | None
    note: str | None


@dataclass(frozen=True)
class PairRow:
    metric: str
    label: str
    group_a: str
    group_b: str
    p_raw: float
    p_holm: float
    n_a: int
    n_b: int
    cliffs_delta: float | None
    cliffs_delta_ci95_low: float | None
    cliffs_delta_ci95_high: float | None
    magnitude: str


def kruskal_rows(groups: Groups, comparisons: Sequence[MetricComparison]) -> list[KruskalRow]:
    """One row per metric: H, df, p, N and epsilon^2 (or why the test does not apply)."""
    rows = []
    for comparison in comparisons:
        samples = samples_of(groups, comparison.metric)
        n = sum(len([v for v in values if math.isfinite(v)]) for values in samples.values())
        k = comparison.kruskal
        effect = epsilon_squared(k.h, n) if k.applicable and k.h is not None else None
        interval = None
        if effect is not None:
            finite = [[v for v in values if math.isfinite(v)] for values in samples.values()]
            interval = epsilon_squared_interval([values for values in finite if values], comparison.metric)
        low, high = interval or (None, None)
        rows.append(KruskalRow(comparison.metric, comparison.label, k.h, k.df, k.p, n, effect, low, high, k.reason))
    return rows


def pair_rows(groups: Groups, comparisons: Sequence[MetricComparison]) -> list[PairRow]:
    """One row per metric and Dunn pair: raw and Holm p, group sizes and Cliff's delta (a vs b)."""
    rows = []
    for comparison in comparisons:
        if not comparison.dunn.applicable:
            continue
        samples = samples_of(groups, comparison.metric)
        for a, b, p_raw, p_holm in comparison.dunn.pairs():
            delta = cliffs_delta(samples[a], samples[b])
            low, high = cliffs_delta_interval(samples[a], samples[b], comparison.metric, a, b) or (None, None)
            rows.append(
                PairRow(
                    comparison.metric,
                    comparison.label,
                    a,
                    b,
                    p_raw,
                    p_holm,
                    len(samples[a]),
                    len(samples[b]),
                    delta,
                    low,
                    high,
                    magnitude(delta),
                )
            )
    return rows
