"""The dashboard's planning page (docs/planning.md): a plan's form, its progress, its table and
plot. Plans run in the background (``app.services.planning.jobs``); their state is in the
database, so any server process answers for them. For the accounts that may create studies."""

from __future__ import annotations

import dataclasses
import threading
from typing import Annotated, Any

from fastapi import APIRouter, File, Form, HTTPException, Query, Request, UploadFile
from fastapi import Path as PathParam
from fastapi.responses import HTMLResponse, RedirectResponse, Response

from app.core.algorithms import Setting
from app.db import MAX_ROW_ID
from app.errors import AppError
from app.services import accounts, planning
from app.services import studies as studies_service
from app.services.planning import PLAN_COUNTERS
from app.web.access import check_writer
from app.web.api_errors import error_responses, status_of
from app.web.auth import csrf_token
from app.web.deps import CsrfChecked, CurrentExperimenter, session_factory
from app.web.schemas import PlanProgress
from app.web.templates import TEMPLATES

router = APIRouter(tags=["dashboard"])
PlanId = Annotated[int, PathParam(ge=1, le=MAX_ROW_ID)]
Text = Annotated[str, Form(max_length=100)]
Choices = Annotated[list[str], Form()]
_runner_guard = threading.Lock()
FORM_DEFAULTS = planning.PlanForm(algorithms=("parenting", "jpal-ha"), counters=("deaths",), pool_trials="200")


def get_plan_runner(request: Request) -> planning.PlanRunner:
    """This app's plan runner (made on first use); marks plans failed whose process stopped."""
    with _runner_guard:
        runner: planning.PlanRunner | None = getattr(request.app.state, "plan_runner", None)
        if runner is None:
            runner = request.app.state.plan_runner = planning.PlanRunner(session_factory(request))
    runner.fail_stale(at_most_every=planning.HEARTBEAT_SECONDS)
    return runner


def _readable_studies(request: Request, experimenter: Any) -> list[Any]:
    factory = session_factory(request)
    visible = accounts.visible_study_ids(factory, experimenter)
    return [s.study for s in studies_service.list_studies(factory) if visible is None or s.study.id in visible]


def _form_page(
    request: Request, experimenter: Any, form: planning.PlanForm, error: str | None = None, status: int = 200
) -> HTMLResponse:
    context = {
        "experimenter": experimenter,
        "csrf": csrf_token(request),
        "form": form,
        "error": error,
        "algorithms": planning.PLAN_ALGORITHMS,
        "counters": PLAN_COUNTERS,
        "settings": [s.value for s in Setting],
        "studies": _readable_studies(request, experimenter),
        "plans": planning.recent_jobs(session_factory(request), experimenter.id),
        "max_pool_trials": planning.MAX_POOL_TRIALS,
        "max_studies": planning.MAX_STUDIES,
        "max_running": planning.MAX_RUNNING_PLANS,
    }
    return TEMPLATES.TemplateResponse(request, "dashboard/plans.html", context, status_code=status)


@router.get("/dashboard/plans", response_class=HTMLResponse)
def plans(
    request: Request,
    experimenter: CurrentExperimenter,
    study_id: Annotated[str, Query(max_length=20)] = "",
) -> HTMLResponse:
    """The planning form (with ``study_id``: the human model of that study chosen) and the
    account's recent plans."""
    check_writer(experimenter)
    get_plan_runner(request)
    form = FORM_DEFAULTS
    if study_id:
        form = dataclasses.replace(FORM_DEFAULTS, human="study", study_id=study_id)
    return _form_page(request, experimenter, form)


@router.post("/dashboard/plans", response_class=HTMLResponse, dependencies=[CsrfChecked])
def start_plan(
    request: Request,
    experimenter: CurrentExperimenter,
    algorithms: Choices = [],  # noqa: B006 (FastAPI copies a default)
    counters: Choices = [],  # noqa: B006
    human: Text = "oracle",
    study_id: Text = "",
    model_json: Annotated[str, Form(max_length=planning.MAX_MODEL_BYTES)] = "",
    model_file: Annotated[UploadFile | None, File()] = None,
    setting: Text = "conservative",
    answer_check: Text = "accept",
    sizes: Text = "",
    alpha: Text = "",
    target: Text = "",
    pool_trials: Text = "",
    studies: Text = "",
    rate: Text = "",
    seed: Text = "",
) -> Response:
    """Start a plan in the background and show its page; a bad field is a 422 page naming it,
    a plan while the server runs as many as it allows a 409 page."""
    check_writer(experimenter)
    form = planning.PlanForm(
        tuple(algorithms),
        tuple(counters),
        human,
        study_id,
        model_json,
        setting,
        answer_check,
        sizes,
        alpha,
        target,
        pool_trials,
        studies,
        rate,
        seed,
    )
    factory = session_factory(request)
    try:
        uploaded = None
        if model_file is not None and model_file.filename:
            uploaded = model_file.file.read(planning.MAX_MODEL_BYTES + 1)
        if form.human == "study":
            chosen = planning.study_id_of(form.study_id)
            if accounts.study_access(factory, experimenter, chosen) is accounts.Access.NONE:
                raise planning.PlanFormError("study_id", f"no study has id {chosen}")  # as one that does not exist
        model, label = planning.human_model_of(form, factory, uploaded)
        parsed = planning.parse_plan_form(form, model, label)
        job_id = get_plan_runner(request).start(experimenter.id, parsed)
    except AppError as error:
        return _form_page(request, experimenter, form, str(error), status_of(error))
    return RedirectResponse(f"/dashboard/plans/{job_id}", status_code=303)


def _job(request: Request, experimenter: Any, plan_id: int) -> Any:
    owner = None if accounts.is_admin(experimenter) else experimenter.id
    try:
        return planning.job_of(session_factory(request), plan_id, owner)
    except planning.PlanNotFound as error:
        raise HTTPException(status_code=404, detail=str(error)) from None


@router.get("/dashboard/plans/{plan_id}", response_class=HTMLResponse)
def plan_page(request: Request, plan_id: PlanId, experimenter: CurrentExperimenter) -> HTMLResponse:
    """One plan: its request, its progress while it runs, then its table and plot."""
    get_plan_runner(request)
    job = _job(request, experimenter, plan_id)
    context = {
        "experimenter": experimenter,
        "csrf": csrf_token(request),
        "job": job,
        "progress": planning.status_json(job),
        "asked": job.request,
        "result": job.result,
    }
    return TEMPLATES.TemplateResponse(request, "dashboard/plan.html", context)


@router.get(
    "/dashboard/plans/{plan_id}/plot.png",
    response_class=Response,
    responses={200: {"content": {"image/png": {}}, "description": "A PNG image"}, **error_responses(401, 404, 422)},
)
def plan_plot(request: Request, plan_id: PlanId, experimenter: CurrentExperimenter) -> Response:
    """The finished plan's plot: power against size, one line per comparison."""
    job = _job(request, experimenter, plan_id)
    if job.plot_png is None:
        raise HTTPException(status_code=404, detail=f"plan {plan_id} has no plot yet ({job.status})")
    return Response(job.plot_png, media_type="image/png", headers={"Cache-Control": "no-store"})


@router.get("/dashboard/api/plans/{plan_id}", response_model=PlanProgress, responses=error_responses(401, 404, 422))
def plan_progress(request: Request, plan_id: PlanId, experimenter: CurrentExperimenter) -> dict[str, Any]:
    """JSON status of one plan (what static/planning.js polls)."""
    get_plan_runner(request)
    return planning.status_json(_job(request, experimenter, plan_id))


@router.post("/dashboard/plans/{plan_id}/stop", response_class=HTMLResponse, dependencies=[CsrfChecked])
def stop_plan(request: Request, plan_id: PlanId, experimenter: CurrentExperimenter) -> Response:
    """Stop a running plan (it is marked failed, "stopped by NAME"; its process ends within
    seconds, whichever server process runs it) and show its page."""
    owner = None if accounts.is_admin(experimenter) else experimenter.id
    try:
        planning.stop_job(session_factory(request), plan_id, owner, experimenter.username)
    except planning.PlanNotFound as error:
        raise HTTPException(status_code=404, detail=str(error)) from None
    return RedirectResponse(f"/dashboard/plans/{plan_id}", status_code=303)
