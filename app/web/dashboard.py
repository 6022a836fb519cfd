"""Experimenter dashboard: studies, participant links and the live monitor.

Every route needs a logged-in experimenter (``CurrentExperimenter``); every state-changing one
checks the CSRF token. Links are listed only in the response that creates them (their tokens are
stored as hashes only). The monitor streams a snapshot every 2 s as Server-Sent Events, with a
JSON endpoint for polling.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Form, Request
from fastapi import Path as PathParam
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, StreamingResponse
from starlette.concurrency import run_in_threadpool
from starlette.responses import Response

from app.db import MAX_ROW_ID
from app.db.models import Study
from app.services import monitor, studies
from app.services.studies import NewLink, StudyForm, StudyValidationError
from app.web.api_errors import error_responses
from app.web.auth import CsrfChecked, CurrentExperimenter, csrf_token, session_factory
from app.web.participant import TEMPLATES

router = APIRouter(prefix="/dashboard", tags=["dashboard"])

STREAM_INTERVAL_SECONDS = 2.0
STREAM_MAX_SECONDS = 15 * 60  # then the browser's EventSource reconnects
STREAM_RETRY_MS = 3000

FIELD_LABELS = {
    "name": "Name",
    "description": "Instructions",
    "algorithms": "Algorithms",
    "setting": "Setting",
    "p_btfq": "p_BTFQ",
    "p_rec": "p_REC",
    "p_atfq": "p_ATFQ",
    "map_art": "Map",
    "answer_check": "Answer check",
    "completion_redirect_url": "Completion redirect URL",
    "links": "Participant links",
}

Id = Annotated[int, PathParam(ge=1, le=MAX_ROW_ID)]
Text = Annotated[str, Form(max_length=100_000)]


def _page(request: Request, name: str, experimenter: Any, status_code: int = 200, **context: Any) -> HTMLResponse:
    base = {"experimenter": experimenter, "csrf": csrf_token(request)}
    return TEMPLATES.TemplateResponse(request, name, {**base, **context}, status_code=status_code)


def _base_url(request: Request) -> str:
    """Where participant links point: JPAL_BASE_URL if set, else the address this page was served on."""
    settings = request.app.state.settings
    return str(settings.base_url if "base_url" in settings.model_fields_set else request.base_url)


# ---- studies ------------------------------------------------------------------------------------


@router.get("", response_class=HTMLResponse)
def index(request: Request, experimenter: CurrentExperimenter) -> Response:
    """The studies with their session counts."""
    return _page(
        request, "dashboard/index.html", experimenter, summaries=studies.list_studies(session_factory(request))
    )


@router.get("/studies/new", response_class=HTMLResponse)
def new_study(request: Request, experimenter: CurrentExperimenter) -> Response:
    """The study form."""
    return _study_form(request, experimenter, StudyForm(), {})


def _study_form(
    request: Request, experimenter: Any, form: StudyForm, errors: dict[str, str], status_code: int = 200
) -> HTMLResponse:
    return _page(
        request,
        "dashboard/study_new.html",
        experimenter,
        status_code,
        form=form,
        errors=errors,
        field_labels=FIELD_LABELS,
        algorithms=studies.ALGORITHMS,
        settings=studies.SETTINGS,
        answer_checks=studies.ANSWER_CHECK_MODES,
        atfq_states=studies.ATFQ_STATES,
        max_links=studies.MAX_LINKS,
    )


@router.post("/studies/new", response_class=HTMLResponse, dependencies=[CsrfChecked])
def create_study(
    request: Request,
    experimenter: CurrentExperimenter,
    name: Text = "",
    description: Text = "",
    algorithms: Annotated[list[str] | None, Form()] = None,
    setting: Text = "conservative",
    p_btfq: Text = "",
    p_rec: Text = "",
    p_atfq: Text = "",
    map_art: Text = "",
    answer_check: Text = "retry",
    completion_redirect_url: Text = "",
    links: Text = "",
    atfq_state: Text = "recorded",
) -> Response:
    """Create the study and its first links; invalid input gives the form again (422)."""
    form = StudyForm(
        name=name,
        description=description,
        algorithms=algorithms or [],
        setting=setting,
        p_btfq=p_btfq,
        p_rec=p_rec,
        p_atfq=p_atfq,
        map_art=map_art,
        answer_check=answer_check,
        completion_redirect_url=completion_redirect_url,
        links=links,
        atfq_state=atfq_state,
    )
    try:
        design, count = studies.validate_study(form)
        study_id, new_links = studies.create_study(session_factory(request), design, count, _base_url(request))
    except StudyValidationError as error:
        return _study_form(request, experimenter, form, error.errors, status_code=422)
    study = studies.get_study(session_factory(request), study_id)
    return _links_page(request, experimenter, study, new_links, status_code=201)


@router.get("/studies/{study_id}", response_class=HTMLResponse)
def study_page(request: Request, experimenter: CurrentExperimenter, study_id: Id) -> Response:
    """The study's settings, the form for more links and the live monitor."""
    return _study_page(request, experimenter, studies.get_study(session_factory(request), study_id))


def _study_page(
    request: Request,
    experimenter: Any,
    study: Study,
    link_error: str | None = None,
    link_count: str = "10",
    status_code: int = 200,
) -> HTMLResponse:
    return _page(
        request,
        "dashboard/study.html",
        experimenter,
        status_code,
        study=study,
        probabilities=studies.effective_probabilities(study),
        snapshot=monitor.snapshot(session_factory(request), study.id),
        idle_after=monitor.IDLE_AFTER_SECONDS,
        link_error=link_error,
        link_count=link_count,
        max_links=studies.MAX_LINKS,
    )


@router.post("/studies/{study_id}/links", response_class=HTMLResponse, dependencies=[CsrfChecked])
def create_links(request: Request, experimenter: CurrentExperimenter, study_id: Id, count: Text = "") -> Response:
    """Create more links and show them (once)."""
    factory = session_factory(request)
    study = studies.get_study(factory, study_id)
    try:
        number = studies.parse_link_count(count)
    except ValueError as error:
        return _study_page(request, experimenter, study, str(error), count, status_code=422)
    new_links = studies.create_links(factory, study_id, number, _base_url(request))
    return _links_page(request, experimenter, study, new_links, status_code=201)


def _links_page(
    request: Request, experimenter: Any, study: Study, new_links: list[NewLink], status_code: int
) -> HTMLResponse:
    response = _page(
        request,
        "dashboard/links.html",
        experimenter,
        status_code,
        study=study,
        links=new_links,
        links_text="\n".join(link.url for link in new_links),
        csv_uri=studies.links_csv_data_uri(new_links),
        csv_name=f"study-{study.id}-links.csv",
    )
    response.headers["Cache-Control"] = "no-store"  # the links are secrets shown once
    return response


# ---- live monitor -------------------------------------------------------------------------------


@router.get("/api/studies/{study_id}/monitor", responses=error_responses(401, 404, 422))
def monitor_json(request: Request, _experimenter: CurrentExperimenter, study_id: Id) -> dict[str, Any]:
    """The monitor's snapshot as JSON (the polling fallback)."""
    return monitor.snapshot(session_factory(request), study_id)


@router.get("/api/studies/{study_id}/monitor/stream")
async def monitor_stream(request: Request, _experimenter: CurrentExperimenter, study_id: Id) -> StreamingResponse:
    """Server-Sent Events: a snapshot now and every 2 s while the client stays connected."""
    first = await run_in_threadpool(monitor.snapshot, session_factory(request), study_id)  # 404 before streaming
    headers = {"Cache-Control": "no-cache", "X-Accel-Buffering": "no"}
    return StreamingResponse(_snapshots(request, study_id, first), media_type="text/event-stream", headers=headers)


async def _snapshots(request: Request, study_id: int, first: dict[str, Any]) -> AsyncIterator[str]:
    """The event stream; the database is read in the thread pool, never on the event loop."""
    yield f"retry: {STREAM_RETRY_MS}\ndata: {json.dumps(first)}\n\n"
    deadline = time.monotonic() + STREAM_MAX_SECONDS
    while time.monotonic() < deadline:
        await asyncio.sleep(STREAM_INTERVAL_SECONDS)
        if await request.is_disconnected():
            return
        data = await run_in_threadpool(monitor.snapshot, session_factory(request), study_id)
        yield f"data: {json.dumps(data)}\n\n"


# ---- session actions ----------------------------------------------------------------------------


@router.post("/sessions/{session_id}/exclude", dependencies=[CsrfChecked])
def exclude_session(request: Request, _experimenter: CurrentExperimenter, session_id: Id) -> Response:
    """Flag the session as excluded from the analysis."""
    return _action_reply(request, monitor.set_excluded(session_factory(request), session_id, True))


@router.post("/sessions/{session_id}/include", dependencies=[CsrfChecked])
def include_session(request: Request, _experimenter: CurrentExperimenter, session_id: Id) -> Response:
    """Undo an exclusion."""
    return _action_reply(request, monitor.set_excluded(session_factory(request), session_id, False))


@router.post("/sessions/{session_id}/abandon", dependencies=[CsrfChecked])
def abandon_session(request: Request, _experimenter: CurrentExperimenter, session_id: Id) -> Response:
    """Close the session: its participant can answer no more (409 if it is finished)."""
    return _action_reply(request, monitor.abandon(session_factory(request), session_id))


def _action_reply(request: Request, brief: dict[str, Any]) -> Response:
    """JSON for monitor.js (``Accept: application/json``), else back to the study page."""
    if "application/json" in request.headers.get("accept", ""):
        return JSONResponse(brief)
    return RedirectResponse(f"/dashboard/studies/{brief['study_id']}", status_code=303)
