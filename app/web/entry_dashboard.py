"""Dashboard routes of the entry link: open, pause or close a study's entry link, a new access
link for a participant who cannot resume in a new browser, and the representative-seed search
of the study form (bounded: app.services.studies.seeds)."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Form, Query, Request
from fastapi import Path as PathParam
from fastapi.responses import HTMLResponse, RedirectResponse
from starlette.concurrency import run_in_threadpool

from app.core.algorithms import AgentConfig, Algorithm, Setting
from app.db import MAX_ROW_ID
from app.errors import Invalid
from app.services import studies
from app.services.studies import parse_probability
from app.web.access import check_session, check_study, check_writer
from app.web.api_errors import error_responses
from app.web.auth import csrf_token
from app.web.deps import CsrfChecked, CurrentExperimenter, session_factory
from app.web.schemas import SeedSearch
from app.web.templates import TEMPLATES

router = APIRouter(prefix="/dashboard", tags=["dashboard"])

Id = Annotated[int, PathParam(ge=1, le=MAX_ROW_ID)]


@router.post(
    "/studies/{study_id}/entry-state",
    dependencies=[CsrfChecked],
    response_class=HTMLResponse,
    status_code=303,
)
def set_entry_state(
    request: Request,
    experimenter: CurrentExperimenter,
    study_id: Id,
    state: Annotated[str, Form(max_length=16)] = "",
) -> RedirectResponse:
    """Open (reopen), pause or close the study's entry link; back to the study page."""
    check_study(request, experimenter, study_id, change=True)
    studies.set_entry_state(session_factory(request), study_id, state)
    return RedirectResponse(f"/dashboard/studies/{study_id}", status_code=303)


@router.post("/sessions/{session_id}/access-link", dependencies=[CsrfChecked], response_class=HTMLResponse)
def issue_access_link(request: Request, experimenter: CurrentExperimenter, session_id: Id) -> HTMLResponse:
    """A new link to the session for its participant, shown once (a viewer may not: 403)."""
    check_session(request, experimenter, session_id, change=True)
    link = studies.issue_access_link(session_factory(request), session_id, request.app.state.settings.base_url)
    context = {"experimenter": experimenter, "csrf": csrf_token(request), "session_id": session_id, "link": link}
    response = TEMPLATES.TemplateResponse(request, "dashboard/access_link.html", context)
    response.headers["Cache-Control"] = "no-store"  # a secret shown once
    return response


@router.get("/api/seeds", response_model=SeedSearch, responses=error_responses(403, 422, 429))
async def representative_seeds(
    request: Request,
    experimenter: CurrentExperimenter,
    algorithm: Annotated[str, Query(max_length=16)] = Algorithm.JPAL_HA.value,
    setting: Annotated[str, Query(max_length=16)] = Setting.CONSERVATIVE.value,
    p_btfq: Annotated[str, Query(max_length=20)] = "",
    p_rec: Annotated[str, Query(max_length=20)] = "",
    p_atfq: Annotated[str, Query(max_length=20)] = "",
    candidates: Annotated[int, Query(ge=2, le=studies.DASHBOARD_MAX_CANDIDATES)] = 2,
    top: Annotated[int, Query(ge=1, le=studies.DASHBOARD_MAX_CANDIDATES)] = 1,
    first: Annotated[int, Query(ge=0, le=2**62)] = 0,
) -> dict[str, Any]:
    """Simulate ``candidates`` seeds (at most 20, one search at a time per server process) and
    list the ``top`` closest to their mean counters."""
    check_writer(experimenter)
    config = _config(algorithm, setting, p_btfq, p_rec, p_atfq)
    found = await run_in_threadpool(studies.representative_seeds_bounded, config, candidates, top, first)
    return {
        "algorithm": algorithm,
        "setting": setting,
        "candidates": found.candidates,
        "optimal": found.optimal,
        "means": found.means,
        "sds": found.sds,
        "seeds": [{"seed": r.seed, "distance": round(r.distance, 4), "counters": r.counters} for r in found.ranked],
    }


def _config(algorithm: str, setting: str, p_btfq: str, p_rec: str, p_atfq: str) -> AgentConfig:
    if algorithm not in {a.value for a in Algorithm}:
        raise Invalid(f"unknown algorithm {algorithm[:16]!r}")
    if setting not in {s.value for s in Setting}:
        raise Invalid(f"the setting is one of {', '.join(s.value for s in Setting)}")
    try:
        values = [parse_probability(v) for v in (p_btfq, p_rec, p_atfq)]
    except ValueError as error:
        raise Invalid(str(error)) from error
    preset = AgentConfig.for_algorithm(algorithm, setting)
    defaults = (preset.p_btfq, preset.p_rec, preset.p_atfq)
    chosen = [d if v is None else v for v, d in zip(values, defaults, strict=True)]
    return AgentConfig.for_algorithm(algorithm, setting, p_btfq=chosen[0], p_rec=chosen[1], p_atfq=chosen[2])
