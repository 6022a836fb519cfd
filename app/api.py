"""A Python API for notebooks: run simulated-human trials into a pandas DataFrame, load a study
bundle into typed DataFrames, and the statistics the analysis pages use. Nothing here starts a
server or touches a database (docs/notebook.md).

>>> from app import api
>>> trials = api.run_trials("jpal-ha", trials=5, seed=0)        # the columns of `jpal simulate --out`
>>> tables = api.compare({"jpal-ha": trials})                   # Table 1, Kruskal-Wallis, Dunn + effect sizes
>>> data = api.load_bundle("study-1-bundle.zip")                # {"sessions": DataFrame, "answers": ...}
>>> data = api.load_parquet("tables/")                          # the same, from `jpal export --format parquet`
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from app.core.algorithms import SETTING_PROBABILITIES, AgentConfig, Setting
from app.services.analysis.effect_sizes import (
    cliffs_delta,
    cliffs_delta_interval,
    epsilon_squared,
    epsilon_squared_interval,
)
from app.services.analysis.group_statistics import (
    TABLE1_METRICS,
    compare_groups,
    dunn_holm,
    kruskal_wallis,
    summary_table,
)
from app.services.analysis.summary_statistics import Summary, summarize
from app.services.data.bundle import load_bundle

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "TABLE1_METRICS",
    "Summary",
    "cliffs_delta",
    "cliffs_delta_interval",
    "compare",
    "compare_groups",
    "dunn_holm",
    "epsilon_squared",
    "epsilon_squared_interval",
    "kruskal_wallis",
    "load_bundle",
    "load_parquet",
    "run_trials",
    "summarize",
    "summary_table",
]

Q_LEARNING = "q-learning"


def run_trials(
    algorithm: str,
    trials: int = 10,
    seed: int = 0,
    setting: str = "conservative",
    p_btfq: float | None = None,
    p_rec: float | None = None,
    p_atfq: float | None = None,
    workers: int = 1,
    numerics: str = "lean-ftz",  # app.core.numerics.DEFAULT_NUMERICS (spelled out: torch loads lazily)
) -> pd.DataFrame:
    """Run ``trials`` trials (parenting, jpal, jpal-ha or q-learning) as `jpal simulate` does:
    one row per trial, the same columns and values as its ``--out`` CSV."""
    import pandas as pd

    from app.services.simulation.batches import SimulationPlan, run_simulation

    chosen = Setting(setting)
    preset = SETTING_PROBABILITIES[chosen]
    p = [
        value if value is not None else default for value, default in zip((p_btfq, p_rec, p_atfq), preset, strict=True)
    ]
    agent = None
    if algorithm != Q_LEARNING:
        agent = AgentConfig.for_algorithm(algorithm, chosen, p_btfq=p[0], p_rec=p[1], p_atfq=p[2])
    plan = SimulationPlan(agent=agent, trials=trials, seed=seed, numerics=numerics)
    return pd.DataFrame([result.as_row() for result in run_simulation(plan, workers)])


def compare(
    groups: Mapping[str, pd.DataFrame | Sequence[Mapping[str, Any]]],
    metrics: Sequence[str] = TABLE1_METRICS,
    optimal_only: bool = True,
) -> dict[str, pd.DataFrame]:
    """The analysis page's tables of named groups of trials (DataFrames from ``run_trials`` or
    lists of counter dicts): "summary" (Table 1), "kruskal" (with epsilon^2) and "dunn" (with
    Cliff's delta). As the page, only trials that found the optimal policy count by default."""
    import pandas as pd

    from app.services.analysis.tables import group_tables

    rows = {name: _records(value, optimal_only) for name, value in groups.items()}
    not_optimal = None
    if optimal_only:
        not_optimal = {name: len(_records(value, False)) - len(rows[name]) for name, value in groups.items()}
    return {
        name: pd.DataFrame(table, columns=[c.name for c in columns])
        for name, (columns, table) in group_tables(rows, metrics, not_optimal).items()
    }


def _records(value: Any, optimal_only: bool) -> list[dict[str, Any]]:
    records = value.to_dict("records") if hasattr(value, "to_dict") else [dict(row) for row in value]
    if optimal_only:
        records = [r for r in records if r.get("optimal_found", True) in (True, "true", "True")]
    return records


def read_trials_csv(path: Path | str) -> pd.DataFrame:
    """A `jpal simulate --out` CSV as a DataFrame (what ``run_trials`` returns)."""
    import pandas as pd

    return pd.read_csv(path)


def load_parquet(directory: Path | str) -> dict[str, pd.DataFrame]:
    """The tables of `jpal export --out DIR --format parquet` as DataFrames with the dtypes of
    ``load_bundle`` (needs pyarrow, the ``parquet`` extra)."""
    from app.services.data.parquet_tables import load_parquet as load

    return load(directory)
