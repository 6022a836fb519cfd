"""The numbers of the analysis pages and of ``jpal analyse``: Table 1's statistics, the group
comparisons (Kruskal-Wallis, Dunn with Holm), effect sizes, a study's per-session quality and
time to train, every table as rows for CSV, the plots (SVG) and the reports' formatting.

One module per job: ``summary_statistics``, ``group_statistics``, ``effect_sizes`` (the
statistics), ``study`` (what a study's analysis page shows), ``questionnaire`` (its
questionnaire's summary), ``tables`` (every table of the pages), ``plots`` and ``reports``.

It may import ``app.core``, ``app.db`` and the packages ``participant``, ``data`` (the answers
table, the quality rows), ``robot`` (a study's robot latencies) and ``simulation`` (stored runs);
it knows no HTTP. The web and the CLI use only the names exported here.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from app.services import lazy_exports

if TYPE_CHECKING:
    from app.services.analysis.group_statistics import TABLE1_METRICS as TABLE1_METRICS
    from app.services.analysis.group_statistics import compare_groups as compare_groups
    from app.services.analysis.group_statistics import metric_label as metric_label
    from app.services.analysis.group_statistics import samples_of as samples_of
    from app.services.analysis.group_statistics import summary_table as summary_table
    from app.services.analysis.plots import box_plot as box_plot
    from app.services.analysis.plots import line_plot as line_plot
    from app.services.analysis.plots import power_plot_png as power_plot_png
    from app.services.analysis.plots import query_heat_map as query_heat_map
    from app.services.analysis.plots import response_time_plot as response_time_plot
    from app.services.analysis.questionnaire import questionnaire_summary as questionnaire_summary
    from app.services.analysis.reports import format_number as format_number
    from app.services.analysis.reports import format_p_value as format_p_value
    from app.services.analysis.reports import format_summary as format_summary
    from app.services.analysis.reports import format_summary_interval as format_summary_interval
    from app.services.analysis.reports import format_sweep_table as format_sweep_table
    from app.services.analysis.reports import format_table as format_table
    from app.services.analysis.reports import run_report as run_report
    from app.services.analysis.reports import simulation_report as simulation_report
    from app.services.analysis.reports import sweep_row as sweep_row
    from app.services.analysis.reports import write_rows_csv as write_rows_csv
    from app.services.analysis.reports import write_run_metadata as write_run_metadata
    from app.services.analysis.reports import write_trials_csv as write_trials_csv
    from app.services.analysis.study import finished_groups as finished_groups
    from app.services.analysis.study import greedy_returns as greedy_returns
    from app.services.analysis.study import overview as overview
    from app.services.analysis.study import query_counts as query_counts
    from app.services.analysis.study import questions_by_steps as questions_by_steps
    from app.services.analysis.study import response_times as response_times
    from app.services.analysis.tables import Table as Table
    from app.services.analysis.tables import group_tables as group_tables
    from app.services.analysis.tables import runs_tables as runs_tables
    from app.services.analysis.tables import study_tables as study_tables
    from app.services.analysis.tables import tables_text as tables_text

# each submodule and the public names it gives the package (loaded when first asked for)
_EXPORTS: dict[str, tuple[str, ...]] = {
    "group_statistics": (
        "TABLE1_METRICS",
        "compare_groups",
        "metric_label",
        "samples_of",
        "summary_table",
    ),
    "plots": (
        "box_plot",
        "line_plot",
        "power_plot_png",
        "query_heat_map",
        "response_time_plot",
    ),
    "questionnaire": ("questionnaire_summary",),
    "reports": (
        "format_number",
        "format_p_value",
        "format_summary",
        "format_summary_interval",
        "format_sweep_table",
        "format_table",
        "run_report",
        "simulation_report",
        "sweep_row",
        "write_rows_csv",
        "write_run_metadata",
        "write_trials_csv",
    ),
    "study": (
        "finished_groups",
        "greedy_returns",
        "overview",
        "query_counts",
        "questions_by_steps",
        "response_times",
    ),
    "tables": (
        "Table",
        "group_tables",
        "runs_tables",
        "study_tables",
        "tables_text",
    ),
}
__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = [
    "TABLE1_METRICS",
    "Table",
    "box_plot",
    "compare_groups",
    "finished_groups",
    "format_number",
    "format_p_value",
    "format_summary",
    "format_summary_interval",
    "format_sweep_table",
    "format_table",
    "greedy_returns",
    "group_tables",
    "line_plot",
    "metric_label",
    "overview",
    "power_plot_png",
    "query_counts",
    "query_heat_map",
    "questionnaire_summary",
    "questions_by_steps",
    "response_time_plot",
    "response_times",
    "run_report",
    "runs_tables",
    "samples_of",
    "simulation_report",
    "study_tables",
    "summary_table",
    "sweep_row",
    "tables_text",
    "write_rows_csv",
    "write_run_metadata",
    "write_trials_csv",
]
