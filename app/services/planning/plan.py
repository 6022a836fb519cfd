"""A plan end to end (``jpal plan``, the dashboard's planning page): the pools (simulated once per
algorithm, or read from per-trial CSVs), then the virtual studies, then its table and cost."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.core.algorithms import Setting
from app.core.randomness import resampling_generator
from app.services.planning.model import HumanModel
from app.services.planning.pool import Row, read_pool, simulate_pool, with_minutes
from app.services.planning.power import (
    DEFAULT_SIZES,
    DEFAULT_STUDIES,
    DEFAULT_TARGET,
    PowerPlan,
    check_request,
    plan_power,
)

if TYPE_CHECKING:
    from app.services.simulation.batches import TrialBackend

OnStage = Callable[[str, int, int], None]  # stage ("pool ALG", "studies"), done, total


@dataclass(frozen=True)
class PlanRequest:
    """What a plan is asked: the arms, their setting and human, the counters, the sizes, the test."""

    algorithms: tuple[str, ...]
    counters: tuple[str, ...] = ("deaths",)
    sizes: tuple[int, ...] = DEFAULT_SIZES
    setting: Setting = Setting.CONSERVATIVE
    model: HumanModel | None = None
    retry: bool = False
    pool_trials: int = 200
    pool_files: Mapping[str, Path] = field(default_factory=dict)  # algorithm -> per-trial CSV
    seed: int = 0
    alpha: float = 0.05
    studies: int = DEFAULT_STUDIES
    target: float = DEFAULT_TARGET

    def check(self) -> None:
        """ValueError with one line for a request that cannot be planned."""
        check_request(self.counters, self.sizes, self.alpha, self.studies, self.target)
        if len(self.algorithms) < 2:
            raise ValueError("a plan compares at least two algorithms")
        for name in self.pool_files:
            if name not in self.algorithms:
                raise ValueError(f"--pool names {name!r}, which is not one of the plan's algorithms")
        if self.pool_trials < 2:
            raise ValueError("the pool needs at least 2 trials per algorithm")
        if "minutes" in self.counters and (self.model is None or not minutes_known(self.model)):
            raise ValueError("the minutes counter needs a human model with response times (jpal fit-human)")


def minutes_known(model: HumanModel) -> bool:
    return any(kind.response_ms is not None for kind in model.kinds.values())


@dataclass(frozen=True)
class PlanResult:
    request: PlanRequest
    power: PowerPlan
    pools: Mapping[str, Sequence[Row]]
    pool_seconds: float
    power_seconds: float

    def minutes_per_participant(self) -> dict[str, float | None]:
        """Each arm's mean expected participant minutes (None without response times)."""
        means: dict[str, float | None] = {}
        for arm, rows in self.pools.items():
            minutes = [row.get("minutes") for row in rows]
            known = [float(m) for m in minutes if isinstance(m, int | float)]
            means[arm] = sum(known) / len(known) if known and len(known) == len(minutes) else None
        return means

    def rows(self, rate_per_hour: float | None = None) -> list[dict[str, Any]]:
        """The plan's table: one row per (counter, comparison, size)."""
        minutes = self.minutes_per_participant()
        rows = []
        for point in self.power.points:
            low, high = point.interval
            arms = (minutes.get(point.first), minutes.get(point.second))
            cost = None
            if rate_per_hour is not None and None not in arms:
                cost = round(point.size * sum(m for m in arms if m is not None) / 60 * rate_per_hour, 2)
            rows.append(
                {
                    "counter": point.counter,
                    "comparison": point.comparison,
                    "size_per_arm": point.size,
                    "power": round(point.power, 4),
                    "power_low": round(low, 4),
                    "power_high": round(high, 4),
                    "virtual_studies": point.studies,
                    "found": point.found,
                    "alpha": self.power.alpha,
                    "smallest_size_reaching_target": self.power.smallest_size(point.counter, point.first, point.second),
                    "pool_p": self.power.pool_p.get((point.counter, point.first, point.second)),
                    "pool_sizes": "/".join(str(self.power.pool_sizes[a]) for a in (point.first, point.second)),
                    "cost": cost,
                }
            )
        return rows

    def plot_series(self) -> dict[str, list[tuple[float, float, float, float]]]:
        """The plot's lines: per "counter: comparison", (size, power, low, high) per size."""
        series: dict[str, list[tuple[float, float, float, float]]] = {}
        for point in self.power.points:
            low, high = point.interval
            series.setdefault(f"{point.counter}: {point.comparison}", []).append((point.size, point.power, low, high))
        return series


def run_plan(request: PlanRequest, backend: TrialBackend | None, on_stage: OnStage | None = None) -> PlanResult:
    """Simulate (or read) the pools, then draw the virtual studies; ``on_stage`` reports progress."""
    request.check()
    started = time.perf_counter()
    pools: dict[str, list[Row]] = {}
    for algorithm in request.algorithms:
        stage = f"pool {algorithm}"
        if algorithm in request.pool_files:
            pools[algorithm] = with_minutes(
                algorithm, read_pool(request.pool_files[algorithm]), request.model, request.retry
            )
            continue
        if backend is None:
            raise ValueError(f"no pool file for {algorithm} and no backend to simulate one")
        counter = _Counter(stage, request.pool_trials, on_stage)
        pools[algorithm] = simulate_pool(
            algorithm,
            request.setting,
            request.model,
            request.pool_trials,
            request.seed,
            backend,
            request.retry,
            counter,
        )
    pool_seconds = time.perf_counter() - started
    started = time.perf_counter()
    generator = resampling_generator("planning", str(request.seed), *request.algorithms)

    def progress(done: int, total: int) -> None:
        if on_stage is not None:
            on_stage("studies", done, total)

    power = plan_power(
        pools, request.counters, request.sizes, generator, request.alpha, request.studies, request.target, progress
    )
    return PlanResult(request, power, pools, pool_seconds, time.perf_counter() - started)


class _Counter:
    """Counts a pool's finished trials for ``on_stage``."""

    def __init__(self, stage: str, total: int, on_stage: OnStage | None) -> None:
        self.stage, self.total, self.on_stage, self.done = stage, total, on_stage, 0

    def __call__(self, _result: object) -> None:
        self.done += 1
        if self.on_stage is not None:
            self.on_stage(self.stage, self.done, self.total)
