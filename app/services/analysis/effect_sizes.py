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

A Dunn pair's row says in ``note`` why its interval is missing or seems to disagree with the
test beside it: a group whose values are all the same (deaths, where a method never drowns) has
no bootstrap variation of its own, so no interval of delta is given (its resamples would only
show the other group's spread and exclude 0 where Dunn's test finds nothing); and the interval is
not adjusted for the number of pairs while Holm's p is, so the two can differ at 5 %.
"""

from __future__ import annotations

import itertools
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from app.services.analysis.group_statistics import Groups, MetricComparison, samples_of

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


# Integer data (every counter) are ranked by counting values instead of sorting: a bootstrap of
# two groups of 1000 trials takes a second instead of a minute. Used while the value histograms of
# all rows stay this small; anything else is ranked by scipy.stats.rankdata.
MAX_HISTOGRAM_CELLS = 4_000_000


def _rank_sums(groups: Sequence[np.ndarray]) -> tuple[list[np.ndarray], np.ndarray]:
    """Along the last axis: each group's sum of midranks within the union of the groups, and
    the ties' sum of t^3 - t (for the tie correction), by counting or by sorting."""
    lowest = min(float(group.min()) for group in groups)
    width = int(max(float(group.max()) for group in groups) - lowest) + 1
    rows = int(np.prod(groups[0].shape[:-1], dtype=np.int64))
    integral = all(np.array_equal(group, np.round(group)) for group in groups)
    if integral and rows * width <= MAX_HISTOGRAM_CELLS:
        return _rank_sums_by_counting(groups, lowest, width)
    return _rank_sums_by_sorting(groups)


def _histograms(group: np.ndarray, lowest: float, width: int) -> np.ndarray:
    rows = group.reshape(-1, group.shape[-1])
    cells = (rows - lowest).astype(np.int64) + np.arange(rows.shape[0], dtype=np.int64)[:, None] * width
    return np.bincount(cells.ravel(), minlength=rows.shape[0] * width).reshape(rows.shape[0], width)


def _rank_sums_by_counting(
    groups: Sequence[np.ndarray], lowest: float, width: int
) -> tuple[list[np.ndarray], np.ndarray]:
    counts = [_histograms(group, lowest, width).astype(np.float64) for group in groups]
    total = np.sum(counts, axis=0)
    midrank = np.cumsum(total, axis=1) - total + (total + 1) / 2  # of each value: below it + its middle
    shape = groups[0].shape[:-1]
    sums = [(count * midrank).sum(axis=1).reshape(shape) for count in counts]
    return sums, (total**3 - total).sum(axis=1).reshape(shape)


def _rank_sums_by_sorting(groups: Sequence[np.ndarray]) -> tuple[list[np.ndarray], np.ndarray]:
    from scipy.stats import rankdata

    ranks = rankdata(np.concatenate(groups, axis=-1), axis=-1)
    n = ranks.shape[-1]
    bounds = np.cumsum([0, *(group.shape[-1] for group in groups)])
    sums = [ranks[..., low:high].sum(axis=-1) for low, high in itertools.pairwise(bounds)]
    # with midranks, sum r^2 = n(n+1)(2n+1)/6 - sum(t^3 - t)/12
    ties = 12 * (n * (n + 1) * (2 * n + 1) / 6 - (ranks**2).sum(axis=-1))
    return sums, ties


def _delta_of_ranks(a: np.ndarray, b: np.ndarray, axis: int = -1) -> np.ndarray:
    """Cliff's delta along the last axis (vectorised for the bootstrap): 2 U / (n_a n_b) - 1,
    with U the Mann-Whitney statistic of ``a`` from midranks; it equals ``cliffs_delta``."""
    n_a, n_b = a.shape[-1], b.shape[-1]
    (sum_a, _sum_b), _ties = _rank_sums([a, b])
    return 2 * (sum_a - n_a * (n_a + 1) / 2) / (n_a * n_b) - 1


def _epsilon_of_groups(*groups: np.ndarray, axis: int = -1) -> np.ndarray:
    """epsilon^2 along the last axis (vectorised) of the tie-corrected H of scipy.stats.kruskal;
    a resample whose values are all identical has no H and no separation: it counts as 0."""
    sizes = [group.shape[-1] for group in groups]
    n = sum(sizes)
    sums, ties = _rank_sums(groups)
    h = 12 / (n * (n + 1)) * sum(total**2 / size for total, size in zip(sums, sizes, strict=True)) - 3 * (n + 1)
    correction = 1 - ties / (n**3 - n)
    with np.errstate(invalid="ignore", divide="ignore"):
        corrected = np.where(correction > 0, h / np.where(correction > 0, correction, 1), 0.0)
    return np.asarray(corrected, dtype=np.float64) / (n - 1)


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
    note: str | None = None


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


def interval_note(
    samples: dict[str, list[float]], constant: str | None, interval: Interval | None, p_holm: float
) -> str | None:
    """Why a pair's interval is missing, or why it may disagree with Holm's p (None: it agrees)."""
    if constant is not None:
        value = samples[constant][0]
        return (
            f"no interval: every value of {constant} is {value:g}, so a bootstrap cannot show that "
            "group's sampling variation; read Dunn's p"
        )
    if interval is None:
        return None
    excludes_zero = interval[0] > 0 or interval[1] < 0
    if excludes_zero != (p_holm < 1 - CONFIDENCE_LEVEL):
        return (
            "the interval is not adjusted for the number of pairs while Holm's p is, and it comes from "
            "a bootstrap, not Dunn's ranks: the two can differ near 5 %"
        )
    return None


def pair_rows(groups: Groups, comparisons: Sequence[MetricComparison]) -> list[PairRow]:
    """One row per metric and Dunn pair: raw and Holm p, group sizes and Cliff's delta (a vs b)."""
    rows = []
    for comparison in comparisons:
        if not comparison.dunn.applicable:
            continue
        samples = samples_of(groups, comparison.metric)
        for a, b, p_raw, p_holm in comparison.dunn.pairs():
            delta = cliffs_delta(samples[a], samples[b])
            constant = next((g for g in (a, b) if len(samples[g]) > 1 and len(set(samples[g])) == 1), None)
            interval = None
            if constant is None:
                interval = cliffs_delta_interval(samples[a], samples[b], comparison.metric, a, b)
            low, high = interval or (None, None)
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
                    interval_note(samples, constant, interval, p_holm),
                )
            )
    return rows
