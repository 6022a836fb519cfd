"""Dashboard routes for stored simulation runs and analysis pages (experimenters only).

Plots are separate SVG images (``…/plots/NAME.svg``) because the CSP forbids the inline styles
matplotlib's SVG contains. Dashboard-launched runs run in one background thread, one at a time;
further launches wait in a queue (see ``app.services.simulation.runs``).
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Form, HTTPException, Query, Request
from fastapi import Path as PathParam
from fastapi.responses import HTMLResponse, RedirectResponse, Response

from app.db import MAX_ROW_ID
from app.services import analysis as analysis_service
from app.services import data, robot, simulation
from app.services.analysis import (
    TABLE1_METRICS,
    compare_groups,
    metric_label,
    questionnaire_summary,
    samples_of,
    summary_table,
)
from app.services.planning import study_human_model
from app.services.simulation import RunError
from app.web.access import check_study, check_writer
from app.web.api_errors import error_responses, status_of
from app.web.auth import csrf_token
from app.web.deps import CsrfChecked, CurrentExperimenter, get_runner, session_factory
from app.web.schemas import RunProgress
from app.web.templates import TEMPLATES

router = APIRouter(tags=["dashboard"])

METRIC_PLOTS: tuple[str, ...] = ("deaths", "btfqs", "atfqs", "steps")
STUDY_PLOTS: tuple[str, ...] = ("response_times", "query_heat_map", "greedy_returns", "questions_by_steps")
MAX_COMPARED_RUNS = 20

RunId = Annotated[int, PathParam(ge=1, le=MAX_ROW_ID)]
StudyId = Annotated[int, PathParam(ge=1, le=MAX_ROW_ID)]
PlotName = Annotated[str, PathParam(max_length=40)]
GroupBy = Annotated[Literal["algorithm", "run"], Query()]
RunsParam = Annotated[list[str] | None, Query()]
ThresholdField = Annotated[str, Form(max_length=40)]
SVG_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {"content": {"image/svg+xml": {"schema": {"type": "string"}}}, "description": "An SVG image"},
    **error_responses(401, 404, 422),
}


def _page(request: Request, experimenter: Any, name: str, context: dict[str, Any], status: int = 200) -> HTMLResponse:
    base = {"experimenter": experimenter, "csrf": csrf_token(request)}
    return TEMPLATES.TemplateResponse(request, f"dashboard/{name}", {**base, **context}, status_code=status)


def _svg(svg: str) -> Response:
    return Response(svg, media_type="image/svg+xml", headers={"Cache-Control": "no-store"})


# ---- simulation runs ------------------------------------------------------------------------


def _simulations_page(
    request: Request, experimenter: Any, form: dict[str, str] | None = None, error: str | None = None, status: int = 200
) -> HTMLResponse:
    runner = get_runner(request)
    context = {
        "runs": simulation.recent_runs(session_factory(request)),
        "algorithms": simulation.DASHBOARD_ALGORITHMS,
        "settings": simulation.SETTINGS,
        "max_trials": simulation.MAX_DASHBOARD_TRIALS,
        "pending": runner.pending(),
        "max_pending": simulation.MAX_PENDING_DASHBOARD_RUNS,
        "form": form or {"algorithm": "jpal-ha", "setting": "conservative", "trials": "100", "seed": "0", "label": ""},
        "error": error,
    }
    return _page(request, experimenter, "simulations.html", context, status)


@router.get("/dashboard/simulations", response_class=HTMLResponse)
def simulations(request: Request, experimenter: CurrentExperimenter) -> HTMLResponse:
    """Stored runs with their progress, and the form that launches one."""
    return _simulations_page(request, experimenter)


@router.post("/dashboard/simulations", response_class=HTMLResponse, dependencies=[CsrfChecked])
def launch_simulation(
    request: Request,
    experimenter: CurrentExperimenter,
    algorithm: Annotated[str, Form(max_length=32)] = "",
    setting: Annotated[str, Form(max_length=32)] = "",
    trials: Annotated[str, Form(max_length=32)] = "",
    seed: Annotated[str, Form(max_length=32)] = "",
    label: Annotated[str, Form(max_length=1000)] = "",
) -> Response:
    """Launch a run in the background (queued behind a running one) and show its page."""
    check_writer(experimenter)
    form = {"algorithm": algorithm, "setting": setting, "trials": trials, "seed": seed, "label": label}
    try:
        run_request = simulation.parse_dashboard_form(algorithm, setting, trials, seed, label)
        run_id = get_runner(request).launch(run_request)
    except RunError as error:
        return _simulations_page(request, experimenter, form, str(error), status_of(error))
    return RedirectResponse(f"/dashboard/simulations/{run_id}", status_code=303)


@router.get("/dashboard/api/simulations/{run_id}", response_model=RunProgress, responses=error_responses(401, 404, 422))
def simulation_progress(request: Request, run_id: RunId, _experimenter: CurrentExperimenter) -> dict[str, Any]:
    """JSON progress of one run (what static/analysis.js polls)."""
    get_runner(request)
    return simulation.progress_json(simulation.get_run(session_factory(request), run_id))


def _run_data(
    request: Request, run_ids: list[int], by: str
) -> tuple[list[Any], dict[str, list[dict[str, int]]], dict[str, int]]:
    runs, trials = simulation.runs_with_trials(session_factory(request), run_ids)
    groups, not_optimal = simulation.trial_groups(runs, trials, by)
    return runs, groups, not_optimal


@router.get("/dashboard/simulations/{run_id}", response_class=HTMLResponse)
def simulation_run(request: Request, run_id: RunId, experimenter: CurrentExperimenter) -> HTMLResponse:
    """One run: its progress, Table-1 summary and distributions."""
    get_runner(request)
    runs, groups, not_optimal = _run_data(request, [run_id], "algorithm")
    context = {
        "run": runs[0],
        "table": summary_table(groups),
        "not_optimal": not_optimal,
        "plots": [(f"/dashboard/simulations/{run_id}/plots/{name}.svg", metric_label(name)) for name in METRIC_PLOTS],
        "table_link": lambda name: f"/dashboard/analysis/tables/{name}.csv?runs={run_id}",
    }
    return _page(request, experimenter, "simulation_run.html", context)


def _metric_plot(groups: dict[str, list[dict[str, int]]], name: str) -> Response:
    if name not in METRIC_PLOTS:
        raise HTTPException(status_code=404, detail=f"no plot {name!r}; plots: {', '.join(METRIC_PLOTS)}")
    label = metric_label(name)
    return _svg(analysis_service.box_plot(samples_of(groups, name), f"{label} per trial", label))


@router.get("/dashboard/simulations/{run_id}/plots/{name}.svg", response_class=Response, responses=SVG_RESPONSE)
def simulation_run_plot(request: Request, run_id: RunId, name: PlotName, _e: CurrentExperimenter) -> Response:
    """A box/strip plot of one counter over the run's trials that found the optimal policy."""
    _runs, groups, _not_optimal = _run_data(request, [run_id], "algorithm")
    return _metric_plot(groups, name)


# ---- comparing runs -------------------------------------------------------------------------


def parse_run_ids(values: list[str] | None) -> list[int]:
    """Run ids from ``runs=1,2,3`` and/or repeated ``runs=`` parameters (422 on bad input)."""
    ids: list[int] = []
    for part in ",".join(values or []).split(","):
        part = part.strip()
        if not part:
            continue
        if not part.isdigit() or not 1 <= int(part) <= MAX_ROW_ID:
            raise HTTPException(status_code=422, detail=f"runs: {part[:40]!r} is not a run id")
        if int(part) not in ids:
            ids.append(int(part))
    if len(ids) > MAX_COMPARED_RUNS:
        raise HTTPException(status_code=422, detail=f"runs: compare at most {MAX_COMPARED_RUNS} runs")
    return ids


@router.get("/dashboard/analysis", response_class=HTMLResponse)
def analysis(
    request: Request, experimenter: CurrentExperimenter, runs: RunsParam = None, by: GroupBy = "algorithm"
) -> HTMLResponse:
    """Compare runs: Table 1 per algorithm (or per run), Kruskal-Wallis, Dunn/Holm, box plots."""
    run_ids = parse_run_ids(runs)
    context: dict[str, Any] = {"kind": "runs", "by": by, "run_ids": ",".join(map(str, run_ids)), "runs": []}
    if run_ids:
        selected, groups, not_optimal = _run_data(request, run_ids, by)
        query = f"runs={context['run_ids']}&by={by}"
        context |= {
            "runs": selected,
            "table": summary_table(groups),
            "not_optimal": not_optimal,
            "comparisons": compare_groups(groups),
            "plots": [(f"/dashboard/analysis/plots/{n}.svg?{query}", metric_label(n)) for n in METRIC_PLOTS],
            "extra_tables": analysis_service.group_tables(groups, not_optimal=not_optimal),
            "table_link": lambda name: f"/dashboard/analysis/tables/{name}.csv?{query}",
        }
    return _page(request, experimenter, "analysis.html", context)


@router.get("/dashboard/analysis/plots/{name}.svg", response_class=Response, responses=SVG_RESPONSE)
def analysis_plot(
    request: Request, name: PlotName, _e: CurrentExperimenter, runs: RunsParam = None, by: GroupBy = "algorithm"
) -> Response:
    """A box/strip plot of one counter, one box per group of the compared runs."""
    run_ids = parse_run_ids(runs)
    if not run_ids:
        raise HTTPException(status_code=422, detail="runs: give at least one run id")
    _runs, groups, _not_optimal = _run_data(request, run_ids, by)
    return _metric_plot(groups, name)


# ---- participant sessions of a study --------------------------------------------------------


@router.get("/dashboard/studies/{study_id}/analysis", response_class=HTMLResponse)
def study_analysis_page(request: Request, study_id: StudyId, experimenter: CurrentExperimenter) -> HTMLResponse:
    """A study's finished sessions per algorithm, response times, query heat map, progress."""
    check_study(request, experimenter, study_id)
    return _study_analysis(request, experimenter, study_id)


@router.post(
    "/dashboard/studies/{study_id}/quality-thresholds", response_class=HTMLResponse, dependencies=[CsrfChecked]
)
def set_quality_thresholds(
    request: Request,
    study_id: StudyId,
    experimenter: CurrentExperimenter,
    fast_ms: ThresholdField = "",
    pause_ms: ThresholdField = "",
    min_agreement: ThresholdField = "",
    max_fast_share: ThresholdField = "",
) -> Response:
    """Store the study's participant-quality thresholds (the monitor, this page and the export
    flag with them); a bad value is a 422 page with the message, and nothing is stored."""
    check_study(request, experimenter, study_id, change=True)
    form = {"fast_ms": fast_ms, "pause_ms": pause_ms, "min_agreement": min_agreement, "max_fast_share": max_fast_share}
    factory = session_factory(request)
    try:
        data.set_study_thresholds(factory, study_id, data.parse_thresholds(form))
    except data.ThresholdsInvalid as error:
        analysis_service.overview(factory, study_id)  # StudyNotFound (404) first
        return _study_analysis(request, experimenter, study_id, form, str(error), status_of(error))
    return RedirectResponse(f"/dashboard/studies/{study_id}/analysis#quality", status_code=303)


def _study_analysis(
    request: Request,
    experimenter: Any,
    study_id: int,
    threshold_form: dict[str, str] | None = None,
    threshold_error: str | None = None,
    status: int = 200,
) -> HTMLResponse:
    factory = session_factory(request)
    summary = analysis_service.overview(factory, study_id)
    thresholds = data.study_thresholds(factory, study_id)
    groups, not_optimal = analysis_service.finished_groups(factory, study_id)
    base = f"/dashboard/studies/{study_id}/analysis/plots"
    names = {
        "response_times": "response times per question kind",
        "query_heat_map": "where questions were asked",
        "greedy_returns": "greedy-check return per episode",
        "questions_by_steps": "questions answered against steps",
    }
    context = {
        "kind": "study",
        "overview": summary,
        "table": summary_table(groups),
        "not_optimal": not_optimal,
        "comparisons": compare_groups(groups, TABLE1_METRICS),
        "plots": [(f"{base}/{name}.svg", alt) for name, alt in names.items()]
        + [(f"{base}/{name}.svg", metric_label(name)) for name in METRIC_PLOTS],
        "extra_tables": analysis_service.study_tables(factory, study_id, groups, not_optimal),
        "table_link": lambda name: f"/dashboard/studies/{study_id}/analysis/tables/{name}.csv",
        "robot_times": robot.robot_times(factory, study_id),  # docs/robot.md
        "thresholds": thresholds,
        "threshold_form": threshold_form or {k: _plain(v) for k, v in thresholds.as_dict().items()},
        "threshold_labels": data.THRESHOLD_LABELS,
        "threshold_error": threshold_error,
        "questionnaire": questionnaire_summary(factory, study_id),  # docs/study-protocol.md
        "human_model": study_human_model(factory, summary.study.name),  # docs/planning.md
        "human_model_link": f"/dashboard/studies/{study_id}/analysis/human-model.json",
    }
    return _page(request, experimenter, "analysis.html", context, status)


def _plain(value: float) -> str:
    """A threshold as the form shows it: 300, not 300.0."""
    return str(int(value)) if float(value).is_integer() else str(value)


def _study_plot(request: Request, study_id: int, name: str) -> str:
    factory = session_factory(request)
    if name == "response_times":
        return analysis_service.response_time_plot(analysis_service.response_times(factory, study_id))
    if name == "query_heat_map":
        counts, grid = analysis_service.query_counts(factory, study_id)
        return analysis_service.query_heat_map(counts, grid)
    if name == "greedy_returns":
        series = analysis_service.greedy_returns(factory, study_id)
        return analysis_service.line_plot(series, "Greedy-check return per episode", "episode", "hidden return")
    series = analysis_service.questions_by_steps(factory, study_id)
    return analysis_service.line_plot(
        series, "Questions answered against steps", "steps executed", "questions answered"
    )


@router.get("/dashboard/studies/{study_id}/analysis/plots/{name}.svg", response_class=Response, responses=SVG_RESPONSE)
def study_analysis_plot(request: Request, study_id: StudyId, name: PlotName, e: CurrentExperimenter) -> Response:
    """One plot of the study's analysis page."""
    check_study(request, e, study_id)
    analysis_service.overview(session_factory(request), study_id)  # StudyNotFound (404) first
    if name in METRIC_PLOTS:
        groups, _not_optimal = analysis_service.finished_groups(session_factory(request), study_id)
        return _metric_plot(groups, name)
    if name not in STUDY_PLOTS:
        raise HTTPException(status_code=404, detail=f"no plot {name!r}; plots: {', '.join(STUDY_PLOTS + METRIC_PLOTS)}")
    return _svg(_study_plot(request, study_id, name))
