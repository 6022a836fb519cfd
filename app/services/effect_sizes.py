"""Effect sizes for the analysis page's tests: epsilon-squared for Kruskal-Wallis and Cliff's
delta for each Dunn pair.

epsilon^2 = H / ((n^2 - 1) / (n + 1)) = H / (n - 1), with n the observations of all groups
(Tomczak & Tomczak 2014). Cliff's delta of groups a and b = (#(x > y) - #(x < y)) / (n_a n_b) over
all pairs x in a, y in b: the probability that a value of a is larger minus that it is smaller
(it equals the rank-biserial correlation). Magnitudes follow Romano et al. (2006): |delta| < 0.147
negligible, < 0.33 small, < 0.474 medium, else large.

No confidence intervals: neither scipy nor scikit-posthocs gives one for these statistics, and a
hand-written bootstrap would be ours, not a well-kept library's.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.services.group_statistics import Groups, MetricComparison, samples_of

MAGNITUDES = ((0.147, "negligible"), (0.33, "small"), (0.474, "medium"))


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


@dataclass(frozen=True)
class KruskalRow:
    metric: str
    label: str
    h: float | None
    df: int | None
    p: float | None
    n: int
    epsilon_squared: float | None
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
    magnitude: str


def kruskal_rows(groups: Groups, comparisons: Sequence[MetricComparison]) -> list[KruskalRow]:
    """One row per metric: H, df, p, N and epsilon^2 (or why the test does not apply)."""
    rows = []
    for comparison in comparisons:
        samples = samples_of(groups, comparison.metric)
        n = sum(len([v for v in values if math.isfinite(v)]) for values in samples.values())
        k = comparison.kruskal
        effect = epsilon_squared(k.h, n) if k.applicable and k.h is not None else None
        rows.append(KruskalRow(comparison.metric, comparison.label, k.h, k.df, k.p, n, effect, k.reason))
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
                    magnitude(delta),
                )
            )
    return rows
