"""Reports of simulated trials and how numbers are written in them, shared by ``jpal`` and the
dashboard.

A run's report (``simulation_report``) holds Table 1's statistics over the trials that found the
optimal policy and lists the others apart; ``jpal simulate`` prints it as JSON or as a table,
``jpal sweep`` turns each configuration's report into a summary row. The number formats
(``format_number`` and the ones built on it) are also the dashboard's template filters, so a
mean ± sd reads the same on the terminal and on the page.

No torch here: a report is built from finished trials.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from app.core.algorithms import Q_LEARNING, AtfqState
from app.core.metrics import COUNTER_NAMES, REPORT_LABELS, TABLE1_COUNTERS
from app.services.analysis.summary_statistics import Summary, summarize_counters

if TYPE_CHECKING:
    from app.core.trial import TrialResult
    from app.services.simulation.sweep import SweepConfig

MISSING = "–"  # a value that does not exist (no trials, a single value's interval, a test that does not apply)
Report = dict[str, object]

# ---- number formats ---------------------------------------------------------------------------


def format_number(value: float | None, digits: int = 2, missing: str = MISSING) -> str:
    """``value`` with ``digits`` decimals; ``missing`` for None or NaN."""
    return missing if value is None or math.isnan(value) else f"{value:.{digits}f}"


def format_mean_sd(mean: float | None, sd: float | None, missing: str = MISSING) -> str:
    """``mean ± sd``, two decimals each."""
    return f"{format_number(mean, missing=missing)} ± {format_number(sd, missing=missing)}"


def format_interval(interval: Sequence[float] | None, missing: str = MISSING) -> str:
    """``[low, high]``, two decimals each; ``missing`` when there is no interval."""
    if not interval:
        return missing
    return f"[{format_number(interval[0], missing=missing)}, {format_number(interval[1], missing=missing)}]"


def format_summary(summary: Summary) -> str:
    """A summary's ``mean ± sd``; ``MISSING`` for an empty sample."""
    return format_mean_sd(summary.mean, summary.sd) if summary.n else MISSING


def format_summary_interval(summary: Summary) -> str:
    """A summary's 95 % interval ``[low, high]``; ``MISSING`` for fewer than two values."""
    return format_interval(summary.ci95)


def format_p_value(value: float | None) -> str:
    """Three decimals, or ``< 0.001``; ``MISSING`` for a test that does not apply."""
    if value is None:
        return MISSING
    return "< 0.001" if value < 0.001 else f"{value:.3f}"


# ---- the report of a run ----------------------------------------------------------------------


def _rounded(value: float) -> float | None:
    return None if math.isnan(value) else round(value, 6)


def summary_json(summary: Summary) -> dict[str, object]:
    """A summary as the report's JSON: rounded to 6 decimals, NaN as null."""
    ci = [round(x, 6) for x in summary.ci95] if summary.ci95 else None
    return {"mean": _rounded(summary.mean), "sd": _rounded(summary.sd), "ci95": ci, "n": summary.n}


def simulation_report(
    algorithm: str,
    setting: str,
    probabilities: tuple[float, float, float],
    seed: int,
    results: list[TrialResult],
    seconds: float,
) -> Report:
    """The JSON report: statistics over trials that found the optimal policy; the rest apart."""
    optimal = [r for r in results if r.optimal_found]
    not_optimal = [r for r in results if not r.optimal_found]
    return {
        "algorithm": algorithm,
        "setting": setting,
        "p_btfq": probabilities[0],
        "p_rec": probabilities[1],
        "p_atfq": probabilities[2],
        "trials": len(results),
        "seed": seed,
        "metrics": {k: summary_json(v) for k, v in summarize_counters(optimal, COUNTER_NAMES).items()},
        "not_optimal": {
            "count": len(not_optimal),
            "trials": [r.index for r in not_optimal],
            "metrics": {k: summary_json(v) for k, v in summarize_counters(not_optimal, TABLE1_COUNTERS).items()},
        },
        "seconds": round(seconds, 3),
        "seconds_per_trial": round(sum(r.seconds for r in results) / len(results), 4),
    }


def run_report(
    algorithm: str,
    setting: str,
    probabilities: tuple[float, float, float],
    seed: int,
    results: list[TrialResult],
    seconds: float,
    numerics: str | None,
    run_id: int | None = None,
    machine: dict[str, str] | None = None,
) -> Report:
    """``jpal simulate``'s report: ``simulation_report``, the numerics the trials ran with (None
    for Q-learning, which has no network), the machine signature they ran on
    (``app.core.machine``: the trials' bits are those of that signature) and the stored run's
    id (with ``--save``)."""
    report = simulation_report(algorithm, setting, probabilities, seed, results, seconds)
    report["numerics"] = numerics
    report["machine"] = machine
    if run_id is not None:
        report["run_id"] = run_id
    return report


# What the metadata beside a trials CSV (``--out FILE`` writes ``FILE.meta.json``) repeats of
# the report: everything needed to run the same trials again and to know whose bits they are.
RUN_METADATA_KEYS = (
    "algorithm",
    "setting",
    "p_btfq",
    "p_rec",
    "p_atfq",
    "atfq_state",
    "trials",
    "seed",
    "numerics",
    "machine",
    "run_id",
)


def metadata_path(trials_csv: Path) -> Path:
    """Where ``jpal simulate --out FILE`` writes the run's metadata: ``FILE.meta.json``."""
    return trials_csv.with_name(trials_csv.name + ".meta.json")


def write_run_metadata(trials_csv: Path, report: Report, app_version: str) -> Path:
    """The metadata of the trials in ``trials_csv`` (``RUN_METADATA_KEYS`` of their report and
    the app version), as JSON beside it; returns its path."""
    metadata: dict[str, object] = {"app_version": app_version, "trials_csv": trials_csv.name}
    metadata.update({key: report[key] for key in RUN_METADATA_KEYS if key in report})
    path = metadata_path(trials_csv)
    path.write_text(json.dumps(metadata, indent=2) + "\n", encoding="utf-8")
    return path


def format_table(report: Report) -> str:
    """The report as ``jpal simulate`` prints it: Table 1's rows, mean ± sd, 95 % CI and N."""
    metrics = report["metrics"]
    assert isinstance(metrics, dict)
    learner = f"{report['algorithm']}, {report['setting']} (p_BTFQ {report['p_btfq']}, p_REC {report['p_rec']}, "
    learner += f"p_ATFQ {report['p_atfq']})"
    if report.get("atfq_state") == AtfqState.CURRENT.value:
        learner += ", ATFQs about the current cell (--atfq-state current)"
    if report["algorithm"] == Q_LEARNING:
        learner = "q-learning (no human: the query probabilities do not apply)"
    lines = [
        f"{learner}: {report['trials']} trials, seed {report['seed']}, {report['seconds']:.1f} s",
        f"{'':18}{'mean ± sd':>18}{'95% CI':>22}{'N':>7}",
    ]
    for name, label in REPORT_LABELS.items():
        m = metrics[name]
        mean_sd = format_mean_sd(m["mean"], m["sd"], missing="nan")
        lines.append(f"{label:18}{mean_sd:>18}{format_interval(m['ci95'], missing='-'):>22}{m['n']:>7}")
    not_optimal = report["not_optimal"]
    assert isinstance(not_optimal, dict)
    lines.append(f"trials without the optimal policy: {not_optimal['count']} (not in the statistics above)")
    return "\n".join(lines)


# ---- a sweep's summary ------------------------------------------------------------------------


def sweep_row(config: SweepConfig, report: Report) -> dict[str, object]:
    """One summary row: the configuration, mean and sd of each reported counter over the trials
    that found the optimal policy, how many did not, and the wall seconds."""
    metrics = report["metrics"]
    not_optimal = report["not_optimal"]
    assert isinstance(metrics, dict) and isinstance(not_optimal, dict)
    row: dict[str, object] = {
        "algorithm": config.algorithm,
        "p_btfq": config.p_btfq,
        "p_rec": config.p_rec,
        "p_atfq": config.p_atfq,
        "atfq_state": config.atfq_state.value,
        "trials": report["trials"],
        "seed": report["seed"],
    }
    for name in REPORT_LABELS:
        row[f"{name}_mean"], row[f"{name}_sd"] = metrics[name]["mean"], metrics[name]["sd"]
    row["not_optimal"] = not_optimal["count"]
    row["seconds"] = report["seconds"]
    row["trials_csv"] = config.file_name()
    return row


def format_sweep_table(rows: Sequence[dict[str, object]]) -> str:
    """The summary rows as a fixed-width table, counters as mean ± sd."""
    headers = ["algorithm", "p_BTFQ", "p_REC", "p_ATFQ", "trials", *REPORT_LABELS.values(), "not optimal", "seconds"]
    table = [
        [
            str(row["algorithm"]),
            *(f"{row[name]}" for name in ("p_btfq", "p_rec", "p_atfq", "trials")),
            *(format_mean_sd(row[f"{name}_mean"], row[f"{name}_sd"], missing="nan") for name in REPORT_LABELS),  # type: ignore[arg-type]
            str(row["not_optimal"]),
            f"{row['seconds']:.1f}",
        ]
        for row in rows
    ]
    widths = [max(len(cells[i]) for cells in [headers, *table]) for i in range(len(headers))]
    lines = [
        "  ".join(cell.rjust(width) for cell, width in zip(cells, widths, strict=True)) for cells in [headers, *table]
    ]
    return "\n".join(lines)


# ---- CSV files --------------------------------------------------------------------------------


def write_trials_csv(path: Path, results: Sequence[TrialResult]) -> None:
    """One row per trial (``TrialResult.as_row``)."""
    write_rows_csv(path, [r.as_row() for r in results])


def write_rows_csv(path: Path, rows: Sequence[dict[str, object]]) -> None:
    """``rows`` as CSV with a header (the first row's keys)."""
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
