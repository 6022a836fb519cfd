"""Statistics across groups (algorithms, runs), as in the paper: a Table-1 summary per group
(mean ± population s.d., 95 % CI, N), the Kruskal-Wallis test across groups and Dunn's post-hoc
test with a Holm-Bonferroni adjustment.

A *group* is a name (an algorithm, or a run) and the counter dicts of its trials or sessions.
Degenerate input (fewer than two groups with data, all values identical) gives a result marked
not applicable, with the reason, instead of an exception.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from app.core.metrics import REPORT_LABELS
from app.services.analysis.summary_statistics import Summary, summarize

TABLE1_METRICS: tuple[str, ...] = tuple(REPORT_LABELS)
METRIC_LABELS = REPORT_LABELS

Groups = Mapping[str, Sequence[Mapping[str, float]]]  # group name -> counter dicts
Samples = Mapping[str, Sequence[float]]  # group name -> values of one metric


def metric_label(metric: str) -> str:
    """The human-readable name of a counter."""
    return METRIC_LABELS.get(metric, metric.replace("_", " "))


def samples_of(groups: Groups, metric: str) -> dict[str, list[float]]:
    """The values of ``metric`` in each group (rows without it are skipped)."""
    return {
        name: [float(row[metric]) for row in rows if isinstance(row.get(metric), int | float)]
        for name, rows in groups.items()
    }


@dataclass(frozen=True)
class SummaryTable:
    """Table 1: one ``Summary`` per (metric, group)."""

    groups: tuple[str, ...]
    metrics: tuple[str, ...]
    cells: dict[tuple[str, str], Summary]

    def cell(self, metric: str, group: str) -> Summary:
        return self.cells[(metric, group)]


def summary_table(groups: Groups, metrics: Sequence[str] = TABLE1_METRICS) -> SummaryTable:
    """Mean ± population s.d., 95 % t-interval and N of every metric in every group."""
    cells = {}
    for metric in metrics:
        for name, values in samples_of(groups, metric).items():
            # every metric of the tables is a count or a duration: none is below 0
            cells[(metric, name)] = summarize(values, lowest=0.0)
    return SummaryTable(groups=tuple(groups), metrics=tuple(metrics), cells=cells)


@dataclass(frozen=True)
class KruskalResult:
    """H statistic, its p-value and degrees of freedom, or why the test does not apply."""

    applicable: bool
    h: float | None = None
    p: float | None = None
    df: int | None = None
    reason: str | None = None


@dataclass(frozen=True)
class DunnResult:
    """Pairwise p-values (raw and Holm-adjusted) between ``groups``, or why the test does not apply."""

    applicable: bool
    groups: tuple[str, ...] = ()
    p_raw: tuple[tuple[float, ...], ...] = ()
    p_holm: tuple[tuple[float, ...], ...] = ()
    reason: str | None = None

    def pairs(self) -> list[tuple[str, str, float, float]]:
        """Each unordered pair once: (group a, group b, raw p, Holm-adjusted p)."""
        return [
            (self.groups[i], self.groups[j], self.p_raw[i][j], self.p_holm[i][j])
            for i in range(len(self.groups))
            for j in range(i + 1, len(self.groups))
        ]


def _usable(samples: Samples) -> tuple[dict[str, list[float]], str | None]:
    """The groups with data, and why a test across them cannot be computed (None if it can)."""
    data = {name: [v for v in values if math.isfinite(v)] for name, values in samples.items()}
    data = {name: values for name, values in data.items() if values}
    if len(data) < 2:
        return data, "not applicable: needs at least two groups with data"
    if len({v for values in data.values() for v in values}) < 2:
        return data, "not applicable: all values are identical"
    return data, None


def kruskal_wallis(samples: Samples) -> KruskalResult:
    """The Kruskal-Wallis H test across the groups (scipy.stats.kruskal, tie-corrected)."""
    data, reason = _usable(samples)
    if reason:
        return KruskalResult(applicable=False, reason=reason)
    # Imported here: scipy.stats adds seconds to every app start, for a test the analysis page runs.
    from scipy import stats as scipy_stats

    h, p = scipy_stats.kruskal(*data.values())
    if not (math.isfinite(h) and math.isfinite(p)):
        return KruskalResult(applicable=False, reason="not applicable: the statistic is undefined for these data")
    return KruskalResult(applicable=True, h=float(h), p=float(p), df=len(data) - 1)


def _dunn_matrix(data: dict[str, list[float]], p_adjust: str | None) -> np.ndarray:
    # Imported here: scikit-posthocs (with pandas and pyplot) adds seconds to every app start.
    import matplotlib

    matplotlib.use("Agg")  # scikit-posthocs imports pyplot
    import pandas as pd
    import scikit_posthocs

    frame = pd.DataFrame(
        {"value": [v for vs in data.values() for v in vs], "group": [name for name, vs in data.items() for _ in vs]}
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        matrix = scikit_posthocs.posthoc_dunn(frame, val_col="value", group_col="group", p_adjust=p_adjust)
    names = list(data)
    return matrix.loc[names, names].to_numpy(dtype=np.float64)


def dunn_holm(samples: Samples) -> DunnResult:
    """Dunn's pairwise test between the groups, raw and Holm-Bonferroni-adjusted
    (scikit_posthocs.posthoc_dunn(..., p_adjust='holm')); the matrices are symmetric, diagonal 1."""
    data, reason = _usable(samples)
    if reason:
        return DunnResult(applicable=False, reason=reason)
    raw = _dunn_matrix(data, None)
    holm = _dunn_matrix(data, "holm")
    if not (np.isfinite(raw).all() and np.isfinite(holm).all()):
        return DunnResult(applicable=False, reason="not applicable: the statistic is undefined for these data")
    return DunnResult(applicable=True, groups=tuple(data), p_raw=_as_rows(raw), p_holm=_as_rows(holm))


def _as_rows(matrix: np.ndarray) -> tuple[tuple[float, ...], ...]:
    return tuple(tuple(float(x) for x in row) for row in matrix)


@dataclass(frozen=True)
class MetricComparison:
    """Kruskal-Wallis and Dunn/Holm for one metric."""

    metric: str
    label: str
    kruskal: KruskalResult
    dunn: DunnResult


def compare_groups(groups: Groups, metrics: Sequence[str] = TABLE1_METRICS) -> list[MetricComparison]:
    """Kruskal-Wallis across the groups and Dunn/Holm between them, metric by metric."""
    comparisons = []
    for metric in metrics:
        samples = samples_of(groups, metric)
        comparisons.append(MetricComparison(metric, metric_label(metric), kruskal_wallis(samples), dunn_holm(samples)))
    return comparisons
