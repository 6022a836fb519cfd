"""Participant routes of the protocol's pages: consent, page visits, practice and questionnaire
(docs/participant-api.md, docs/study-protocol.md). Thin: app.services.participant.protocol.steps does the work."""

from __future__ import annotations

from typing import Any, Literal

from fastapi import APIRouter
from pydantic import BaseModel, ConfigDict, Field

from app.services.participant import MAX_RESPONSE_MS, protocol
from app.web.api_errors import error_responses
from app.web.deps import Manager
from app.web.participant import Token
from app.web.schemas import PageVisit, PracticeResult, ProtocolState

router = APIRouter(tags=["participant"])


class ConsentBody(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    choice: Literal["agreed", "declined"]


class VisitBody(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    page: Literal["consent", "instructions", "practice", "training", "questionnaire", "debrief"]
    event: Literal["entered", "left"]


class PracticeBody(BaseModel):
    """An answer to practice question ``question`` (the fields of an answer, docs/participant-api.md)."""

    model_config = ConfigDict(extra="forbid", strict=True)

    question: int = Field(ge=0, le=100)
    kind: Literal["pair", "justified_pair", "hypothetical", "extra_preference"]
    preference: Literal["first", "second", "either", "neither", "none"] | None = None
    warning: bool | None = None
    response_ms: int = Field(ge=0, le=MAX_RESPONSE_MS)


class QuestionnaireBody(BaseModel):
    """The questionnaire's answers by item id: a whole number (Likert, NASA-TLX, the index of a
    choice), a text, or null for a skipped optional item. The values are checked against the
    study's items by the service, which names the item at fault."""

    model_config = ConfigDict(extra="forbid", strict=True)

    answers: dict[str, Any] = Field(max_length=200)


@router.get("/api/sessions/{token}/protocol", response_model=ProtocolState, responses=error_responses(404, 422))
def protocol_state(token: Token, manager: Manager) -> dict[str, Any]:
    return protocol.protocol_state(manager.session_factory, token)


@router.post("/api/sessions/{token}/consent", response_model=ProtocolState, responses=error_responses(404, 409, 422))
def consent(token: Token, body: ConsentBody, manager: Manager) -> dict[str, Any]:
    return protocol.give_consent(manager.session_factory, token, body.choice)


@router.post("/api/sessions/{token}/pages", response_model=PageVisit, responses=error_responses(404, 422))
def page_visit(token: Token, body: VisitBody, manager: Manager) -> dict[str, Any]:
    return protocol.record_visit(manager.session_factory, token, body.page, body.event)


@router.post("/api/sessions/{token}/practice", response_model=PracticeResult, responses=error_responses(404, 409, 422))
def practice(token: Token, body: PracticeBody, manager: Manager) -> dict[str, Any]:
    return protocol.practice_answer(manager.session_factory, token, protocol.PracticeAttempt(**body.model_dump()))


@router.post(
    "/api/sessions/{token}/questionnaire", response_model=ProtocolState, responses=error_responses(404, 409, 422)
)
def questionnaire(token: Token, body: QuestionnaireBody, manager: Manager) -> dict[str, Any]:
    return protocol.submit_questionnaire(manager.session_factory, token, body.answers)
