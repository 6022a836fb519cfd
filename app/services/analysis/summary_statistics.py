"""Summary statistics of one sample (the trials of a run, the sessions of an algorithm): mean,
population s.d. (as the paper), 95% CI, N. Comparisons across samples are in
``app.services.analysis.group_statistics``."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from app.core.metrics import COUNTER_NAMES

if TYPE_CHECKING:  # app.core.trial loads torch, which the reports of finished trials do not need
    from app.core.trial import TrialResult


@dataclass(frozen=True)
class Summary:
    mean: float
    sd: float  # population standard deviation (ddof=0), as the paper reports
    ci95: tuple[float, float] | None  # t-interval of the mean; None for a single value
    n: int

    def as_dict(self) -> dict[str, object]:
        return {"mean": self.mean, "sd": self.sd, "ci95": list(self.ci95) if self.ci95 else None, "n": self.n}


def summarize(values: Sequence[float], lowest: float | None = None) -> Summary:
    """Mean, population s.d., the 95 % t-interval of the mean and N. ``lowest``: the least value
    the quantity can take (0 for a count): the interval is cut there, as no mean lies below it
    (a t-interval of rare deaths would otherwise reach below 0 deaths)."""
    data = np.asarray(values, dtype=np.float64)
    n = len(data)
    if n == 0:
        return Summary(math.nan, math.nan, None, 0)
    mean = float(data.mean())
    if n == 1:
        return Summary(mean, 0.0, None, 1)
    # scipy.stats.t.ppf is this function (its _ppf); scipy.special alone imports in a third of the
    # time, and only here: `jpal serve` does not load it until the dashboard's analysis is asked for
    from scipy.special import stdtrit

    half = float(stdtrit(n - 1, 0.975) * data.std(ddof=1) / math.sqrt(n))
    low = mean - half if lowest is None else max(lowest, mean - half)
    return Summary(mean, float(data.std(ddof=0)), (low, mean + half), n)


def summarize_counters(results: Iterable[TrialResult], names: Sequence[str] = COUNTER_NAMES) -> dict[str, Summary]:
    rows = [r.counters.as_dict() for r in results]
    return {name: summarize([row[name] for row in rows], lowest=0.0) for name in names}  # counts
