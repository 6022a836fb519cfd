"""The replay of a participant session for experimenters: the page and its two JSON endpoints."""

from __future__ import annotations

import threading
from typing import Annotated, Any

from fastapi import APIRouter, Query, Request
from fastapi import Path as PathParam
from fastapi.responses import HTMLResponse

from app.db import MAX_ROW_ID, exports
from app.services import replay
from app.services.replay import PolicyReplayer
from app.web.access import check_session
from app.web.api_errors import error_responses
from app.web.auth import CurrentExperimenter, csrf_token, session_factory
from app.web.participant import TEMPLATES

router = APIRouter(prefix="/dashboard", tags=["dashboard"])

Id = Annotated[int, PathParam(ge=1, le=MAX_ROW_ID)]
_REPLAYER_GUARD = threading.Lock()


def get_replayer(request: Request) -> PolicyReplayer:
    """The app's policy replayer (made on first use; it caches replayed agents)."""
    state = request.app.state
    with _REPLAYER_GUARD:
        replayer: PolicyReplayer | None = getattr(state, "replayer", None)
        if replayer is None:
            replayer = state.replayer = PolicyReplayer(session_factory(request))
    return replayer


@router.get("/sessions/{session_id}/replay", response_class=HTMLResponse)
def replay_page(request: Request, session_id: Id, experimenter: CurrentExperimenter) -> HTMLResponse:
    """The grid, the timeline and the policy of one session, frame by frame."""
    check_session(request, experimenter, session_id)
    factory = session_factory(request)
    participant_session = replay.load_session(factory, session_id)
    with factory() as db:
        study = exports.study_name(db, participant_session.study_id) or ""
    context = {
        "experimenter": experimenter,
        "csrf": csrf_token(request),
        "session": replay.session_summary(participant_session, study),
    }
    return TEMPLATES.TemplateResponse(request, "dashboard/replay.html", context)


@router.get("/api/sessions/{session_id}/timeline", responses=error_responses(401, 404, 422))
def timeline(request: Request, session_id: Id, experimenter: CurrentExperimenter) -> dict[str, Any]:
    """The session, its map and one frame per logged event."""
    check_session(request, experimenter, session_id)
    return replay.timeline(session_factory(request), session_id)


@router.get("/api/sessions/{session_id}/policy", responses=error_responses(401, 404, 422))
def policy(
    request: Request,
    session_id: Id,
    experimenter: CurrentExperimenter,
    answers: Annotated[int | None, Query(ge=0, le=1_000_000, description="answers replayed (default: all)")] = None,
) -> dict[str, Any]:
    """The probabilities of the four moves in every free cell after ``answers`` stored answers."""
    check_session(request, experimenter, session_id)
    return get_replayer(request).policy(session_id, answers)
