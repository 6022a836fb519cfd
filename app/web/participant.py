"""Participant routes: the page behind a session link and its JSON API (docs/participant-api.md)."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from fastapi import APIRouter, Header, Request
from fastapi import Path as PathParam
from fastapi.responses import HTMLResponse
from markupsafe import Markup
from pydantic import BaseModel, ConfigDict, Field

from app.services import robot
from app.services.participant import (
    MAX_RESPONSE_MS,
    SIMULATED_HEADER,
    AnswerSubmission,
    SessionManager,
    hash_token,
    protocol,
)
from app.services.studies import completion_url, record_url_params, screenout_url
from app.web.api_errors import error_responses
from app.web.deps import Manager
from app.web.messages import page_messages
from app.web.schemas import AnswerReply, SessionState, ShowMe
from app.web.templates import TEMPLATES

router = APIRouter()

# Tokens are URL-safe base64; anything else cannot be one of ours.
Token = Annotated[str, PathParam(min_length=16, max_length=64, pattern=r"^[A-Za-z0-9_-]+$")]


class AnswerBody(BaseModel):
    """An answer to the pending question (see the API document for which fields each kind needs)."""

    # strict: no "0" or true for a number, no "yes" for a boolean (the API document's types)
    model_config = ConfigDict(extra="forbid", strict=True)

    seq: int = Field(ge=0, le=1_000_000, description="the number of the question being answered")
    kind: Literal["episode_gate", "pair", "justified_pair", "hypothetical", "extra_preference"]
    preference: Literal["first", "second", "either", "neither", "none"] | None = None
    warning: bool | None = None
    response_ms: int = Field(ge=0, le=MAX_RESPONSE_MS)
    preference_ms: int | None = Field(default=None, ge=0, le=MAX_RESPONSE_MS)


@router.get(
    "/api/sessions/{token}",
    tags=["participant"],
    response_model=SessionState,
    response_model_exclude_unset=True,  # board_hidden only where the robot hides the agent
    responses=error_responses(404, 409, 422, 503),
)
def session_state(token: Token, manager: Manager) -> dict[str, Any]:
    return _with_robot(manager, token, _with_completion_url(manager, token, manager.state(token)))


@router.post(
    "/api/sessions/{token}/answers",
    tags=["participant"],
    response_model=AnswerReply,
    response_model_exclude_unset=True,
    responses=error_responses(404, 409, 413, 422, 429, 503),
)
def submit_answer(
    token: Token,
    body: AnswerBody,
    manager: Manager,
    simulated: Annotated[
        str | None,
        Header(
            alias=SIMULATED_HEADER,
            max_length=16,
            description="`bot` from a simulated participant (`jpal bot`): its answers are marked simulated.",
        ),
    ] = None,
) -> dict[str, Any]:
    shown = robot.AnswerShown(body.seq)  # 409 while the robot moves: the question is not shown yet
    submission = AnswerSubmission(**body.model_dump(), simulated=simulated == "bot")
    reply = manager.submit(token, submission, check=shown)
    _with_robot(manager, token, _with_completion_url(manager, token, reply["state"]), shown.state)
    return reply


@router.post(
    "/api/sessions/{token}/show-me",
    tags=["participant"],
    response_model=ShowMe,
    responses=error_responses(404, 409, 422),
)
def show_me(token: Token, manager: Manager) -> dict[str, Any]:
    """ "Show me!" once finished: the learned greedy walk (the session's robot drives it too)."""
    return {"moves": robot.show_me_for_token(manager.session_factory, hash_token(token))}


def _with_robot(
    manager: SessionManager, token: str, state: dict[str, Any], known: robot.RobotState | None = None
) -> dict[str, Any]:
    """Add the robot's fields (docs/robot.md); the question is withheld while the robot moves.
    ``known``: the robot's state read before the answer (a session without one is not read again)."""
    return robot.with_robot(manager.session_factory, hash_token(token), state, known)


def _with_completion_url(manager: SessionManager, token: str, state: dict[str, Any]) -> dict[str, Any]:
    """Add ``completion_url`` (the study's redirect once finished, else null) and
    ``screenout_url`` (its screen-out redirect once timed out or declined, else null)."""
    state["completion_url"] = completion_url(manager.session_factory, token, state)
    state["screenout_url"] = screenout_url(manager.session_factory, token, state)
    return state


@router.get("/s/{token}", response_class=HTMLResponse, tags=["participant"])
def participant_page(request: Request, token: Token, manager: Manager) -> HTMLResponse:
    context = {**manager.page_context(token), **protocol_page(manager, token)}
    record_url_params(manager.session_factory, token, request.query_params)  # e.g. PROLIFIC_PID, first open only
    page = {"token": token, **page_messages(context["language"]), **context}  # in the study's language
    return TEMPLATES.TemplateResponse(request, "participant.html", page)


def protocol_page(manager: SessionManager, token: str) -> dict[str, Any]:
    """The protocol's pages for the template; the texts are HTML made safe by the service."""
    texts = protocol.page_texts(manager.session_factory, token)
    for name in ("consent_html", "debrief_html"):
        texts[name] = Markup(texts[name])  # nosec B704 # Markdown rendered with raw HTML off (protocol.markdown)
    return texts
