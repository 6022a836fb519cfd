"""The pools a plan resamples: simulated trials per algorithm, run once with the human model's
fallible human (or the perfect oracle), or read from a per-trial CSV of ``jpal simulate --out``.

Each row is a trial's counters plus ``minutes``: the participant minutes its questions would take
at the model's mean response time per kind (the time to train, for a human; None without the
response times). In a retry study a departing answer is asked again, so each kind's time is
divided by (1 - its largest departure probability): an upper bound on the attempts.
"""

from __future__ import annotations

import csv
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.core.algorithms import AgentConfig, Setting
from app.services.planning.model import GATE_KIND, HumanModel

if TYPE_CHECKING:
    from app.services.simulation.batches import OnTrialDone, TrialBackend

Row = dict[str, Any]
PLAN_COUNTERS: tuple[str, ...] = ("deaths", "btfqs", "human_questions", "steps", "episodes", "minutes")
# Which counters count the questions of each kind (a justified pair counts in p_* and jp_*).
KIND_COUNTERS: dict[str, tuple[str, ...]] = {
    "pairs": ("p_btfq", "p_atfq"),
    "extra_preference": ("pextra_btfq", "pextra_atfq", "pextra_deadly_pattern"),
    "hypothetical": ("janew_btfq", "janew_atfq", "janew_deadly_pattern"),
    GATE_KIND: ("episodes",),
}


def pair_kind(algorithm: str) -> str:
    """The kind of pair question ``algorithm`` asks."""
    return "pair" if algorithm == "parenting" else "justified_pair"


def questions_by_kind(algorithm: str, row: Mapping[str, Any]) -> dict[str, int]:
    """How many questions of each kind (episode gates included) a trial's counters say it asked."""
    counts = {kind: sum(int(row.get(name) or 0) for name in names) for kind, names in KIND_COUNTERS.items()}
    counts[pair_kind(algorithm)] = counts.pop("pairs")
    return counts


def expected_minutes(algorithm: str, row: Mapping[str, Any], model: HumanModel | None, retry: bool) -> float | None:
    """The participant minutes a trial's questions take at the model's mean response times."""
    if model is None:
        return None
    total_ms = 0.0
    for kind, count in questions_by_kind(algorithm, row).items():
        if count == 0:
            continue
        mean_ms = model.mean_ms(kind)
        if mean_ms is None:
            return None
        attempts = 1.0
        if retry and kind in model.kinds and kind != GATE_KIND:
            attempts = 1.0 / max(1e-9, 1.0 - model.kinds[kind].departure_probability())
        total_ms += count * mean_ms * attempts
    return total_ms / 60_000


def simulate_pool(
    algorithm: str,
    setting: Setting,
    model: HumanModel | None,
    trials: int,
    seed: int,
    backend: TrialBackend,
    retry: bool = False,
    on_trial_done: OnTrialDone | None = None,
) -> list[Row]:
    """``trials`` simulated trials of ``algorithm`` answered by the model's human (the oracle if
    None); trial i depends only on (seed, i), on whichever backend."""
    from app.services.simulation.batches import SimulationPlan

    human = None if model is None else model.departure_rates()
    plan = SimulationPlan(
        agent=AgentConfig.for_algorithm(algorithm, setting), trials=trials, seed=seed, human=human, retry=retry
    )
    return with_minutes(algorithm, [r.as_row() for r in backend.run(plan, on_trial_done)], model, retry)


def with_minutes(algorithm: str, rows: Sequence[Row], model: HumanModel | None, retry: bool) -> list[Row]:
    return [{**row, "minutes": expected_minutes(algorithm, row, model, retry)} for row in rows]


def read_pool(path: Path) -> list[Row]:
    """The trials of a per-trial CSV (``jpal simulate --out``); ValueError naming what is wrong."""
    try:
        with path.open(newline="", encoding="utf-8") as handle:
            rows = list(csv.DictReader(handle))
    except OSError as error:
        raise ValueError(f"{path}: cannot read the pool ({error.strerror or error})") from None
    if not rows or "deaths" not in rows[0]:
        raise ValueError(f"{path}: not a per-trial CSV of jpal simulate --out (no trials or no deaths column)")
    parsed: list[Row] = []
    for row in rows:
        try:
            parsed.append({key: _number(value) for key, value in row.items()})
        except ValueError:
            raise ValueError(f"{path}: trial {row.get('trial')!r} has a value that is not a number") from None
    return parsed


def _number(text: str | None) -> object:
    if text in (None, ""):
        return None
    if text in ("True", "False"):
        return text == "True"
    value = float(text)
    return int(value) if value.is_integer() else value
