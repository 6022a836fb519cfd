"""Experimenter dashboard: studies, participant links and the live monitor.

Every route needs a logged-in account (``CurrentExperimenter``) with access to what it names
(app.web.access: role, owner, share list); every state-changing one checks the CSRF token.
Links are listed only in the response that creates them (their tokens are stored as hashes
only). The monitor streams a snapshot every 2 s as Server-Sent Events, with a
JSON endpoint for polling.
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Form, HTTPException, Request
from fastapi import Path as PathParam
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse, StreamingResponse
from starlette.concurrency import run_in_threadpool
from starlette.responses import Response

from app.db import MAX_ROW_ID
from app.db.models import Study
from app.languages import SOURCE_LANGUAGE, language_name, shipped_languages
from app.services import accounts, studies
from app.services.participant.protocol import EXAMPLE_PROTOCOL
from app.services.studies import NewLink, StudyForm, StudyValidationError
from app.web.access import check_session, check_study, check_writer
from app.web.api_errors import error_responses
from app.web.auth import csrf_token
from app.web.deps import CsrfChecked, CurrentExperimenter, DbFactory, session_factory
from app.web.draining import shutting_down
from app.web.schemas import MonitorSnapshot, SessionBrief
from app.web.templates import TEMPLATES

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
    "robot_wait": "Wait for the robot",
    "robot_timeout_s": "Robot timeout",
    "robot_shows_position": "The robot shows the position",
    "language": "Participants' language",
    "max_participants": "Maximum participants",
    "count_inactive": "Unfinished sessions count",
    "completion_code_mode": "Completion code",
    "fixed_completion_code": "Fixed completion code",
    "screenout_redirect_url": "Screen-out redirect URL",
    "screenout_code": "Screen-out code",
    "seeds": "Seeds",
    "idle_limit_min": "Inactivity limit",
    "resume_policy": "Resuming in a new browser",
    "entry_rate_limit": "New sessions per address",
    "require_recruitment_id": "Require a recruitment id",
    "start_deadline_min": "Start deadline",
    "protocol": "Protocol",
}

Id = Annotated[int, PathParam(ge=1, le=MAX_ROW_ID)]
Text = Annotated[str, Form(max_length=100_000)]
ACTION_RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {"model": SessionBrief, "description": "The session after the action (with Accept: application/json)"},
    303: {"description": "Back to the study page (a form post)"},
    **error_responses(404, 409, 422),
}


def _page(request: Request, name: str, experimenter: Any, status_code: int = 200, **context: Any) -> HTMLResponse:
    base = {"experimenter": experimenter, "csrf": csrf_token(request)}
    return TEMPLATES.TemplateResponse(request, name, {**base, **context}, status_code=status_code)


def _base_url(request: Request) -> str:
    """Where participant links point: JPAL_BASE_URL if set, else the address `jpal serve` was told
    to serve on (never the request's Host header, which any client can set)."""
    return str(request.app.state.settings.base_url)


# ---- studies ------------------------------------------------------------------------------------


@router.get("", response_class=HTMLResponse)
def index(request: Request, experimenter: CurrentExperimenter) -> Response:
    """The studies the account may read, with their session counts."""
    visible = accounts.visible_study_ids(session_factory(request), experimenter)
    summaries = [s for s in studies.list_studies(session_factory(request)) if visible is None or s.study.id in visible]
    return _page(request, "dashboard/index.html", experimenter, summaries=summaries)


@router.get("/studies/new", response_class=HTMLResponse)
def new_study(request: Request, experimenter: CurrentExperimenter) -> Response:
    """The study form."""
    check_writer(experimenter)
    return study_form_page(request, experimenter, StudyForm(), {})


def study_form_page(
    request: Request,
    experimenter: Any,
    form: StudyForm,
    errors: dict[str, str],
    status_code: int = 200,
    study: Study | None = None,
) -> HTMLResponse:
    """The new-study form, or (``study`` given) the study's edit page."""
    launched = study is not None and studies.is_launched(session_factory(request), study.id)
    return _page(
        request,
        "dashboard/study_new.html",
        experimenter,
        status_code,
        study=study,
        launched=launched,
        locked_after_launch=studies.LOCKED_FORM_FIELDS if launched else frozenset(),
        form=form,
        errors=errors,
        field_labels=FIELD_LABELS,
        algorithms=studies.ALGORITHMS,
        settings=studies.SETTINGS,
        answer_checks=studies.ANSWER_CHECK_MODES,
        atfq_states=studies.ATFQ_STATES,
        languages=[(language, language_name(language)) for language in shipped_languages()],
        max_links=studies.MAX_LINKS,
        seed_max_candidates=studies.DASHBOARD_MAX_CANDIDATES,
        example_protocol=json.dumps(EXAMPLE_PROTOCOL, indent=2),
    )


def posted_study_form(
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
    robot_wait: Text = "",
    robot_timeout_s: Text = "30",
    robot_shows_position: Text = "",
    atfq_state: Text = "recorded",
    language: Text = SOURCE_LANGUAGE,
    max_participants: Text = "",
    count_inactive: Text = "",
    completion_code_mode: Text = "random",
    fixed_completion_code: Text = "",
    screenout_redirect_url: Text = "",
    screenout_code: Text = "",
    seed_policy: Text = "random",
    seeds: Text = "",
    idle_limit_min: Text = "30",
    resume_policy: Text = "verified",
    entry_rate_limit: Text = "10",
    require_recruitment_id: Text = "",
    start_deadline_min: Text = "5",
    protocol: Text = "",
) -> StudyForm:
    """The study form as posted (the new-study and the edit page send the same fields)."""
    return StudyForm(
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
        robot_wait=robot_wait,
        robot_timeout_s=robot_timeout_s,
        robot_shows_position=robot_shows_position,
        atfq_state=atfq_state,
        language=language,
        max_participants=max_participants,
        count_inactive=count_inactive,
        completion_code_mode=completion_code_mode,
        fixed_completion_code=fixed_completion_code,
        screenout_redirect_url=screenout_redirect_url,
        screenout_code=screenout_code,
        seed_policy=seed_policy,
        seeds=seeds,
        idle_limit_min=idle_limit_min,
        resume_policy=resume_policy,
        entry_rate_limit=entry_rate_limit,
        require_recruitment_id=require_recruitment_id,
        start_deadline_min=start_deadline_min,
        protocol=protocol,
    )


PostedStudyForm = Annotated[StudyForm, Depends(posted_study_form)]


@router.post("/studies/new", response_class=HTMLResponse, dependencies=[CsrfChecked])
def create_study(request: Request, experimenter: CurrentExperimenter, form: PostedStudyForm) -> Response:
    """Create the study (owned by the account) and its first links; invalid input gives the form
    again (422)."""
    check_writer(experimenter)
    try:
        design, count = studies.validate_study(form)
        study_id, new_links = studies.create_study(
            session_factory(request), design, count, _base_url(request), owner_id=experimenter.id
        )
    except StudyValidationError as error:
        return study_form_page(request, experimenter, form, error.errors, status_code=422)
    study = studies.get_study(session_factory(request), study_id)
    return _links_page(request, experimenter, study, new_links, status_code=201)


@router.get("/studies/{study_id}", response_class=HTMLResponse)
def study_page(request: Request, experimenter: CurrentExperimenter, study_id: Id) -> Response:
    """The study's settings, the form for more links and the live monitor."""
    check_study(request, experimenter, study_id)
    return _study_page(request, experimenter, studies.get_study(session_factory(request), study_id))


def _study_page(
    request: Request,
    experimenter: Any,
    study: Study,
    link_error: str | None = None,
    link_count: str = "10",
    status_code: int = 200,
    share_error: str | None = None,
) -> HTMLResponse:
    return _page(
        request,
        "dashboard/study.html",
        experimenter,
        status_code,
        study=study,
        probabilities=studies.effective_probabilities(study),
        snapshot=studies.monitor_snapshot(session_factory(request), study.id),
        idle_after=studies.IDLE_AFTER_SECONDS,
        link_error=link_error,
        link_count=link_count,
        max_links=studies.MAX_LINKS,
        shared_with=accounts.shared_with(session_factory(request), study.id),
        may_share=accounts.may_share(experimenter, study),
        share_error=share_error,
        # a viewer needs no entry: whoever has the link can make sessions
        entry_url=studies.entry_url(_base_url(request), study.entry_key) if accounts.can_write(experimenter) else None,
        changes=studies.changes_of(session_factory(request), study.id),
        launched=studies.is_launched(session_factory(request), study.id),
        previews=studies.previews_of(session_factory(request), study.id),
    )


@router.post("/studies/{study_id}/shares", response_class=HTMLResponse, dependencies=[CsrfChecked])
def share_study(
    request: Request,
    experimenter: CurrentExperimenter,
    study_id: Id,
    username: Annotated[str, Form(max_length=100)] = "",
    action: Annotated[str, Form(max_length=16)] = "share",
) -> Response:
    """Share the study with an account, or stop (its owner or an admin only). An unknown name
    gets the same 303 as a known one; the study page lists the accounts it is shared with."""
    check_study(request, experimenter, study_id, change=True)
    factory = session_factory(request)
    study = studies.get_study(factory, study_id)
    if not accounts.may_share(experimenter, study):
        raise HTTPException(status_code=403, detail="only the study's owner or an admin can share it")
    try:
        accounts.share(factory, study_id, username.strip(), shared=action != "remove")
    except accounts.UnknownAccount:
        pass  # answered as a share that worked: the form does not tell which accounts exist
    except accounts.AccessError as error:
        return _study_page(request, experimenter, study, status_code=422, share_error=str(error))
    return RedirectResponse(f"/dashboard/studies/{study_id}", status_code=303)


@router.post("/studies/{study_id}/links", response_class=HTMLResponse, dependencies=[CsrfChecked])
def create_links(request: Request, experimenter: CurrentExperimenter, study_id: Id, count: Text = "") -> Response:
    """Create more links and show them (once)."""
    check_study(request, experimenter, study_id, change=True)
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


@router.get("/api/studies/{study_id}/monitor", response_model=MonitorSnapshot, responses=error_responses(401, 404, 422))
def monitor_json(
    request: Request, experimenter: CurrentExperimenter, factory: DbFactory, study_id: Id
) -> dict[str, Any]:
    """The monitor's snapshot as JSON (the polling fallback)."""
    check_study(request, experimenter, study_id)
    return studies.monitor_snapshot(factory, study_id)


STREAM_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {
        "content": {"text/event-stream": {"schema": {"type": "string"}}},
        "description": "Server-Sent Events, each's data a MonitorSnapshot as JSON",
    },
    **error_responses(401, 404, 422),
}


@router.get("/api/studies/{study_id}/monitor/stream", response_class=StreamingResponse, responses=STREAM_RESPONSE)
async def monitor_stream(request: Request, experimenter: CurrentExperimenter, study_id: Id) -> StreamingResponse:
    """Server-Sent Events: a snapshot now and every 2 s while the client stays connected."""
    await run_in_threadpool(check_study, request, experimenter, study_id)
    first = await run_in_threadpool(
        studies.monitor_snapshot, session_factory(request), study_id
    )  # 404 before streaming
    headers = {"Cache-Control": "no-cache", "X-Accel-Buffering": "no"}
    return StreamingResponse(_snapshots(request, study_id, first), media_type="text/event-stream", headers=headers)


async def _snapshots(request: Request, study_id: int, first: dict[str, Any]) -> AsyncIterator[str]:
    """The event stream; the database is read in the thread pool, never on the event loop."""
    yield f"retry: {STREAM_RETRY_MS}\ndata: {json.dumps(first)}\n\n"
    deadline = time.monotonic() + STREAM_MAX_SECONDS
    while time.monotonic() < deadline:
        await asyncio.sleep(STREAM_INTERVAL_SECONDS)
        if shutting_down.is_set() or await request.is_disconnected():
            return  # shutting down: the browser's EventSource reconnects to the next server
        data = await run_in_threadpool(studies.monitor_snapshot, session_factory(request), study_id)
        yield f"data: {json.dumps(data)}\n\n"


# ---- session actions ----------------------------------------------------------------------------


@router.post("/sessions/{session_id}/exclude", dependencies=[CsrfChecked], responses=ACTION_RESPONSES)
def exclude_session(request: Request, experimenter: CurrentExperimenter, session_id: Id) -> Response:
    """Flag the session as excluded from the analysis."""
    check_session(request, experimenter, session_id, change=True)
    return _action_reply(request, studies.set_excluded(session_factory(request), session_id, True))


@router.post("/sessions/{session_id}/include", dependencies=[CsrfChecked], responses=ACTION_RESPONSES)
def include_session(request: Request, experimenter: CurrentExperimenter, session_id: Id) -> Response:
    """Undo an exclusion."""
    check_session(request, experimenter, session_id, change=True)
    return _action_reply(request, studies.set_excluded(session_factory(request), session_id, False))


@router.post("/sessions/{session_id}/abandon", dependencies=[CsrfChecked], responses=ACTION_RESPONSES)
def abandon_session(request: Request, experimenter: CurrentExperimenter, session_id: Id) -> Response:
    """Close the session: its participant can answer no more (409 if it is finished)."""
    check_session(request, experimenter, session_id, change=True)
    return _action_reply(request, studies.abandon_session(session_factory(request), session_id))


def _action_reply(request: Request, brief: dict[str, Any]) -> Response:
    """JSON for monitor.js (``Accept: application/json``), else back to the study page."""
    if "application/json" in request.headers.get("accept", ""):
        return JSONResponse(SessionBrief.model_validate(brief).model_dump(mode="json"))
    return RedirectResponse(f"/dashboard/studies/{brief['study_id']}", status_code=303)
