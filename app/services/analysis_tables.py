"""Every table of the analysis pages as rows with their columns, so each can be downloaded as
CSV: Table 1, Kruskal-Wallis with epsilon^2, Dunn pairs with Cliff's delta, and for a study the
participant quality and the time to train per algorithm."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.services import effect_sizes, quality
from app.services.columns import Column
from app.services.group_statistics import TABLE1_METRICS, Groups, compare_groups, summary_table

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
)
KRUSKAL_COLUMNS = (
    Column("metric", "string", "Counter."),
    Column("label", "string", "Its name."),
    Column("h", "number", "Kruskal-Wallis H (tie-corrected)."),
    Column("df", "integer", "Degrees of freedom."),
    Column("p", "number", "p-value."),
    Column("n", "integer", "Observations in all groups."),
    Column("epsilon_squared", "number", "Effect size epsilon^2 = H / (n - 1)."),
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
    Column("magnitude", "string", "negligible, small, medium or large (Romano et al. 2006)."),
)
TRAINING_TIME_COLUMNS = (
    Column("algorithm", "string", "Algorithm."),
    Column("n", "integer", "Sessions with answers (excluded ones left out)."),
    Column("wall_mean_s", "number", "Mean wall time, first to last training answer.", unit="s"),
    Column("wall_sd_s", "number", "Its population standard deviation.", unit="s"),
    Column("active_mean_s", "number", "Mean active time (pauses over the threshold removed).", unit="s"),
    Column("active_sd_s", "number", "Its population standard deviation.", unit="s"),
)
GROUP_TABLES = ("summary", "kruskal", "dunn")
STUDY_TABLES = (*GROUP_TABLES, "quality", "time_to_train")


def group_tables(groups: Groups, metrics: Sequence[str] = TABLE1_METRICS) -> dict[str, Table]:
    """Table 1, Kruskal-Wallis and Dunn pairs of the groups, with their effect sizes."""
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


def study_tables(factory: Factory, study_id: int, groups: Groups) -> dict[str, Table]:
    """The group tables plus participant quality and time to train (default thresholds), of the
    sessions not excluded (as everything on the page; quality.csv of the export has them all)."""
    rows = [r for r in quality.quality_records(factory, study_id) if not r["excluded"]]
    times = [asdict(t) for t in quality.training_time_by_algorithm(rows)]
    return {
        **group_tables(groups),
        "quality": (quality.QUALITY_COLUMNS, rows),
        "time_to_train": (TRAINING_TIME_COLUMNS, times),
    }
