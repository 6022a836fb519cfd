"""``jpal analyse``: the run comparison page of the dashboard, on the command line — Table 1,
Kruskal-Wallis with epsilon^2 and Dunn pairs with Cliff's delta (with their bootstrap intervals)
of stored simulation runs, as text or JSON."""

from __future__ import annotations

import json
from enum import StrEnum
from typing import Annotated

import typer

from app.cli.database import migrated_session_factory
from app.db import MAX_ROW_ID


class GroupBy(StrEnum):
    algorithm = "algorithm"
    run = "run"


class AnalysisFormat(StrEnum):
    table = "table"
    json = "json"


def parse_run_ids(values: list[str]) -> list[int]:
    """Run ids from ``--runs 1,2,3`` and/or repeated ``--runs``, each once, in the order given."""
    ids: list[int] = []
    for part in ",".join(values).split(","):
        part = part.strip()
        if not part:
            continue
        if not part.isdigit() or not 1 <= int(part) <= MAX_ROW_ID:
            raise typer.BadParameter(f"{part[:40]!r} is not a run id", param_hint="'--runs'")
        if int(part) not in ids:
            ids.append(int(part))
    if not ids:
        raise typer.BadParameter("give at least one run id", param_hint="'--runs'")
    return ids


def analyse(
    runs: Annotated[list[str], typer.Option("--runs", help="Stored simulation run ids: 1,2,3 and/or --runs repeated.")],
    by: Annotated[GroupBy, typer.Option(case_sensitive=False, help="Group the trials by algorithm or by run.")] = (
        GroupBy.algorithm
    ),
    output_format: Annotated[AnalysisFormat, typer.Option("--format", case_sensitive=False)] = AnalysisFormat.table,
    as_json: Annotated[bool, typer.Option("--json", help="The same as --format json.")] = False,
) -> None:
    """Compare stored simulation runs as the dashboard's analysis page does (docs/data.md)."""
    run_ids = parse_run_ids(runs)
    from app.services import analysis as analysis_service

    factory = migrated_session_factory()
    analysis = analysis_service.runs_tables(factory, run_ids, by.value)  # RunNotFound: one error line
    if as_json or output_format is AnalysisFormat.json:
        typer.echo(json.dumps(analysis, indent=2))
        return
    names = ", ".join(f"#{run['id']} {run['algorithm']} ({run['setting']})" for run in analysis["runs"])
    typer.echo(f"Runs {names}, grouped by {by.value}")
    not_optimal = ", ".join(f"{group} {count}" for group, count in analysis["not_optimal"].items())
    typer.echo(f"Trials that did not find the optimal policy (left out): {not_optimal}\n")
    typer.echo(analysis_service.tables_text(analysis["tables"]))
