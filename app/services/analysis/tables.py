"""Every table of the analysis pages as rows with their columns, so each can be downloaded as
CSV: Table 1, Kruskal-Wallis with epsilon^2, Dunn pairs with Cliff's delta, and for a study the
participant quality and the time to train per algorithm."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.services.analysis import effect_sizes
from app.services.analysis.group_statistics import TABLE1_METRICS, Groups, compare_groups, summary_table
from app.services.data import quality
from app.services.data.columns import Column

Factory = sessionmaker[Session]
Table = tuple[tuple[Column, ...], list[dict[str, Any]]]

SUMMARY_COLUMNS = (
    Column("metric", "string", "Counter."),
    Column("group", "string", "Algorithm (or run)."),
    Column("mean", "number", "Mean."),
    Column("sd", "number", "Population standard deviation (ddof=0, as the paper)."),
    Column("ci95_low", "number", "Lower end of the 95 % t-interval of the mean."),
    Column("ci95_high", "number", "Upper end of the 95 % t-interval of the mean."),
    Column("n", "integer", "Trials or sessions."),
    Column("not_optimal", "integer", "Trials or finished sessions of the group that did not find the optimal policy."),
)
KRUSKAL_COLUMNS = (
    Column("metric", "string", "Counter."),
    Column("label", "string", "Its name."),
    Column("h", "number", "Kruskal-Wallis H (tie-corrected)."),
    Column("df", "integer", "Degrees of freedom."),
    Column("p", "number", "p-value."),
    Column("n", "integer", "Observations in all groups."),
    Column("epsilon_squared", "number", "Effect size epsilon^2 = H / (n - 1)."),
    Column("epsilon_squared_ci95_low", "number", "Lower end of its 95 % BCa bootstrap interval (docs/data.md)."),
    Column("epsilon_squared_ci95_high", "number", "Upper end of its 95 % BCa bootstrap interval."),
    Column("note", "string", "Why the test does not apply (empty if it does)."),
)
PAIR_COLUMNS = (
    Column("metric", "string", "Counter."),
    Column("label", "string", "Its name."),
    Column("group_a", "string", "First group."),
    Column("group_b", "string", "Second group."),
    Column("p_raw", "number", "Dunn's test p-value."),
    Column("p_holm", "number", "Holm-Bonferroni-adjusted p-value."),
    Column("n_a", "integer", "Values in group a."),
    Column("n_b", "integer", "Values in group b."),
    Column("cliffs_delta", "number", "Cliff's delta of a against b (-1 to 1; > 0: a larger)."),
    Column("cliffs_delta_ci95_low", "number", "Lower end of its 95 % BCa bootstrap interval (docs/data.md)."),
    Column("cliffs_delta_ci95_high", "number", "Upper end of its 95 % BCa bootstrap interval."),
    Column("magnitude", "string", "negligible, small, medium or large (Romano et al. 2006)."),
    Column(
        "note",
        "string",
        "Why the interval is missing (a group with one value throughout) or may disagree with the Holm p beside it.",
    ),
)
TRAINING_TIME_COLUMNS = (
    Column("algorithm", "string", "Algorithm."),
    Column("n", "integer", "Sessions with answers (excluded ones left out)."),
    Column("wall_mean_s", "number", "Mean wall time, first to last training answer.", unit="s"),
    Column("wall_sd_s", "number", "Its population standard deviation.", unit="s"),
    Column("active_mean_s", "number", "Mean active time (pauses over the threshold removed).", unit="s"),
    Column("active_sd_s", "number", "Its population standard deviation.", unit="s"),
)
ROBOT_TIME_COLUMNS = (
    Column("session_id", "integer", "Participant session id."),
    Column("algorithm", "string", "The session's algorithm."),
    Column("status", "string", "The session's status."),
    Column("commands", "integer", "Robot commands acknowledged."),
    Column("robot_s", "number", "The robot's total driving time.", unit="s"),
    Column("move_median_ms", "number", "Median time per move.", unit="ms"),
    Column("session_s", "number", "First answer to the session's end (or last activity).", unit="s"),
)
GROUP_TABLES = ("summary", "kruskal", "dunn")
GROUP_COLUMNS = {"summary": SUMMARY_COLUMNS, "kruskal": KRUSKAL_COLUMNS, "dunn": PAIR_COLUMNS}
TABLE_TITLES = {
    "summary": "Table 1 (trials that found the optimal policy)",
    "kruskal": "Kruskal-Wallis across groups, with epsilon^2 and its 95 % bootstrap interval",
    "dunn": "Dunn pairs (Holm-adjusted), with Cliff's delta and its 95 % bootstrap interval",
}
STUDY_TABLES = (*GROUP_TABLES, "quality", "time_to_train", "robot_times")


def group_tables(
    groups: Groups, metrics: Sequence[str] = TABLE1_METRICS, not_optimal: Mapping[str, int] | None = None
) -> dict[str, Table]:
    """Table 1 (with the trials per group that did not find the optimal policy, if given),
    Kruskal-Wallis and Dunn pairs of the groups, with their effect sizes."""
    table = summary_table(groups, metrics)
    summary = [
        {
            "metric": metric,
            "group": group,
            "mean": cell.mean,
            "sd": cell.sd,
            "ci95_low": cell.ci95[0] if cell.ci95 else None,
            "ci95_high": cell.ci95[1] if cell.ci95 else None,
            "n": cell.n,
            "not_optimal": None if not_optimal is None else not_optimal.get(group, 0),
        }
        for metric in table.metrics
        for group in table.groups
        for cell in [table.cell(metric, group)]
    ]
    comparisons = compare_groups(groups, metrics)
    return {
        "summary": (SUMMARY_COLUMNS, summary),
        "kruskal": (KRUSKAL_COLUMNS, [asdict(r) for r in effect_sizes.kruskal_rows(groups, comparisons)]),
        "dunn": (PAIR_COLUMNS, [asdict(r) for r in effect_sizes.pair_rows(groups, comparisons)]),
    }


def study_tables(
    factory: Factory, study_id: int, groups: Groups, not_optimal: Mapping[str, int] | None = None
) -> dict[str, Table]:
    """The group tables plus participant quality and time to train (with the study's thresholds),
    of the sessions not excluded (as everything on the page; quality.csv of the export has them
    all), and the robot's time per session (docs/robot.md)."""
    from app.services.robot import channel as robot  # the robot channel's module, loaded only when a study is analysed

    rows = [r for r in quality.quality_records(factory, study_id) if not r["excluded"]]
    times = [asdict(t) for t in quality.training_time_by_algorithm(rows)]
    return {
        **group_tables(groups, not_optimal=not_optimal),
        "quality": (quality.QUALITY_COLUMNS, rows),
        "time_to_train": (TRAINING_TIME_COLUMNS, times),
        "robot_times": (ROBOT_TIME_COLUMNS, [asdict(r) for r in robot.robot_times(factory, study_id)]),
    }


# ---- stored simulation runs (the run comparison page and `jpal analyse --runs`) ---------------


def runs_tables(factory: Factory, run_ids: Sequence[int], by: str = "algorithm") -> dict[str, Any]:
    """The run comparison page's numbers for stored runs as one JSON-ready record: the runs, the
    grouping, the trials per group that did not find the optimal policy, and the group tables
    (summary, kruskal with epsilon^2, dunn with Cliff's delta) as lists of rows."""
    from app.services.simulation import runs as simulation_runs

    runs, trials = simulation_runs.runs_with_trials(factory, run_ids)  # RunNotFound
    groups, not_optimal = simulation_runs.trial_groups(runs, trials, by)
    by_id = {run.id: run for run in runs}
    return {
        "runs": [_run_facts(by_id[run_id]) for run_id in run_ids],
        "by": by,
        "not_optimal": not_optimal,
        "tables": {
            name: [_finite(row) for row in rows]
            for name, (_columns, rows) in group_tables(groups, not_optimal=not_optimal).items()
        },
    }


def _run_facts(run: Any) -> dict[str, Any]:
    names = (
        "id",
        "label",
        "algorithm",
        "setting",
        "p_btfq",
        "p_rec",
        "p_atfq",
        "trials",
        "seed",
        "numerics",
        "status",
        "machine",
    )
    return {name: getattr(run, name) for name in names}


def _finite(row: dict[str, Any]) -> dict[str, Any]:
    """The row with NaN (a mean of no value) as None: JSON has no NaN."""
    return {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in row.items()}


def tables_text(tables: dict[str, list[dict[str, Any]]]) -> str:
    """The group tables as aligned plain text, one block per table (what `jpal analyse` prints)."""
    blocks = []
    for name, title in TABLE_TITLES.items():
        rows = tables.get(name, [])
        columns = [c.name for c in GROUP_COLUMNS[name]]
        cells = [columns] + [[_text(row.get(column)) for column in columns] for row in rows]
        widths = [max(len(line[i]) for line in cells) for i in range(len(columns))]
        lines = [title] + ["  ".join(c.ljust(w) for c, w in zip(line, widths, strict=True)).rstrip() for line in cells]
        if not rows:
            lines.append("(no rows)")
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def _text(value: Any) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)
