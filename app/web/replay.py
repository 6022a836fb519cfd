"""The replay of a participant session for experimenters: the page and its two JSON endpoints."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi import Path as PathParam
from fastapi.responses import HTMLResponse

from app.db import MAX_ROW_ID
from app.services import data
from app.web.access import check_session
from app.web.api_errors import error_responses
from app.web.auth import csrf_token
from app.web.deps import CurrentExperimenter, DbFactory, Replayer
from app.web.schemas import Policy, Timeline
from app.web.templates import TEMPLATES

router = APIRouter(prefix="/dashboard", tags=["dashboard"])

Id = Annotated[int, PathParam(ge=1, le=MAX_ROW_ID)]


@router.get("/sessions/{session_id}/replay", response_class=HTMLResponse)
def replay_page(
    request: Request, factory: DbFactory, session_id: Id, experimenter: CurrentExperimenter
) -> HTMLResponse:
    """The grid, the timeline and the policy of one session, frame by frame."""
    check_session(request, experimenter, session_id)
    context = {
        "experimenter": experimenter,
        "csrf": csrf_token(request),
        "session": data.summary_of(factory, session_id),
    }
    return TEMPLATES.TemplateResponse(request, "dashboard/replay.html", context)


@router.get("/api/sessions/{session_id}/timeline", response_model=Timeline, responses=error_responses(401, 404, 422))
def timeline(request: Request, experimenter: CurrentExperimenter, factory: DbFactory, session_id: Id) -> dict[str, Any]:
    """The session, its map and one frame per logged event."""
    check_session(request, experimenter, session_id)
    return data.timeline(factory, session_id)


@router.get("/api/sessions/{session_id}/policy", response_model=Policy, responses=error_responses(401, 404, 422))
def policy(
    request: Request,
    experimenter: CurrentExperimenter,
    replayer: Replayer,
    session_id: Id,
    answers: Annotated[int | None, Query(ge=0, le=1_000_000, description="answers replayed (default: all)")] = None,
) -> dict[str, Any]:
    """The probabilities of the four moves in every free cell after ``answers`` stored answers."""
    check_session(request, experimenter, session_id)
    return replayer.policy(session_id, answers)
