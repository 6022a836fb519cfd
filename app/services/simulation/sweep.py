"""A grid of simulation settings (``jpal sweep``): every combination of algorithms and query
probabilities, each configuration run with the same seed.

The same seed for every configuration gives common random numbers: trial i of each configuration
draws from generators derived from (seed, i), so differences between configurations are not
blurred by different luck. The configurations' samples are therefore paired by trial index, not
independent.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from app.core.algorithms import Q_LEARNING, AgentConfig, Algorithm, AtfqState

# torch loads only when the sweep runs, so that a bad list is answered at once
if TYPE_CHECKING:
    from app.core.fallible_human import DepartureRates
    from app.core.trial import TrialResult
    from app.services.simulation.batches import OnTrialDone, TrialBackend

SWEEP_ALGORITHMS: tuple[str, ...] = tuple(a.value for a in Algorithm)
MAX_CONFIGURATIONS = 256  # a typo such as 20 values per list should not start days of work
MAX_ITEMS = 100  # per list


@dataclass(frozen=True)
class SweepConfig:
    """One point of the grid."""

    algorithm: str
    p_btfq: float
    p_rec: float
    p_atfq: float
    atfq_state: AtfqState = AtfqState.RECORDED

    @property
    def probabilities(self) -> tuple[float, float, float]:
        return (self.p_btfq, self.p_rec, self.p_atfq)

    def agent(self) -> AgentConfig:
        """The published configuration of the algorithm with these probabilities."""
        return AgentConfig.for_algorithm(
            self.algorithm, p_btfq=self.p_btfq, p_rec=self.p_rec, p_atfq=self.p_atfq, atfq_state=self.atfq_state
        )

    def file_name(self) -> str:
        """The per-trial CSV's name, e.g. ``jpal-ha_btfq0.95_rec0.8_atfq0.8.csv`` (repr: exact, unique);
        ``_current`` is appended in the published code's ATFQ mode."""
        mode = "" if self.atfq_state is AtfqState.RECORDED else f"_{self.atfq_state.value}"
        return f"{self.algorithm}_btfq{self.p_btfq!r}_rec{self.p_rec!r}_atfq{self.p_atfq!r}{mode}.csv"


def _items(text: str) -> list[str]:
    items = [item.strip() for item in text.split(",")]
    if any(not item for item in items):
        raise ValueError(f"empty item in {text!r} (give values separated by single commas)")
    if len(items) > MAX_ITEMS:
        raise ValueError(f"at most {MAX_ITEMS} values, got {len(items)}")
    return items


def _no_duplicates(values: Sequence[object], text: str) -> None:
    if len(set(values)) != len(values):
        raise ValueError(f"a value is repeated in {text!r}")


def parse_algorithms(text: str) -> tuple[str, ...]:
    """``jpal-ha,jpal`` → ("jpal-ha", "jpal"); ValueError with one line for anything else."""
    names = [item.lower() for item in _items(text)]
    for name in names:
        if name == Q_LEARNING:
            raise ValueError("q-learning has no query probabilities to sweep; run it with jpal simulate")
        if name not in SWEEP_ALGORITHMS:
            raise ValueError(f"{name!r} is not one of {', '.join(SWEEP_ALGORITHMS)}")
    _no_duplicates(names, text)
    return tuple(names)


def parse_probabilities(text: str) -> tuple[float, ...]:
    """``0.8,0.9`` → (0.8, 0.9), each within [0, 1]; ValueError with one line for anything else."""
    values = []
    for item in _items(text):
        try:
            value = float(item)
        except ValueError:
            raise ValueError(f"{item!r} is not a number") from None
        if not (math.isfinite(value) and 0.0 <= value <= 1.0):
            raise ValueError(f"{item} is not within [0, 1]")
        values.append(value)
    _no_duplicates(values, text)
    return tuple(values)


def grid(
    algorithms: Sequence[str],
    p_btfq: Sequence[float],
    p_rec: Sequence[float],
    p_atfq: Sequence[float],
    atfq_state: AtfqState = AtfqState.RECORDED,
) -> list[SweepConfig]:
    """Every combination, algorithms outermost, in the order given; at most MAX_CONFIGURATIONS."""
    size = len(algorithms) * len(p_btfq) * len(p_rec) * len(p_atfq)
    if size > MAX_CONFIGURATIONS:
        raise ValueError(f"the grid has {size} configurations; at most {MAX_CONFIGURATIONS} (split the sweep)")
    points = itertools.product(algorithms, p_btfq, p_rec, p_atfq)
    return [SweepConfig(*point, atfq_state=atfq_state) for point in points]


def run_sweep(
    configs: Sequence[SweepConfig],
    trials: int,
    seed: int,
    backend: TrialBackend,
    on_trial_done: OnTrialDone | None = None,
    numerics: str = "lean-ftz",  # app.core.numerics.DEFAULT_NUMERICS (spelled out: torch loads lazily)
    lockstep: int | None = None,
    human: DepartureRates | None = None,
    retry: bool = False,
) -> Iterator[tuple[SweepConfig, list[TrialResult], float]]:
    """Each configuration in turn (all of ``trials`` with the same ``seed``), spread over the
    backend; yields it with its trials, ordered by index, and its wall seconds. ``numerics``
    "batched" trains ``lockstep`` trials per worker together (default: the measured default).
    ``human`` (departure rates of a human model) answers in place of the perfect oracle, refused
    and asked again on a departure when ``retry``."""
    from app.services.simulation.batches import SimulationPlan

    for config in configs:
        started = time.perf_counter()
        plan = SimulationPlan(
            agent=config.agent(), trials=trials, seed=seed, numerics=numerics, human=human, retry=retry
        )
        if lockstep is not None:
            plan = dataclasses.replace(plan, lockstep=lockstep)
        results = backend.run(plan, on_trial_done)
        yield config, results, time.perf_counter() - started
