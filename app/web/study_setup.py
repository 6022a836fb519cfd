"""Dashboard routes of setting a study up after it was created: its edit page (every option
until the first answer, then what does not change the data's meaning: app.services.studies.edit),
the experimenter's preview as a participant (app.services.studies.preview), and the protocol check
the form's protocol editor asks as the experimenter types."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Form, Request
from fastapi import Path as PathParam
from fastapi.responses import HTMLResponse, RedirectResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.responses import Response

from app.db import MAX_ROW_ID
from app.services import studies
from app.services.participant.protocol import MAX_SPEC_LENGTH, ProtocolSpecError, parse_protocol_text, render_markdown
from app.services.studies import StudyValidationError
from app.web.access import check_study, check_writer
from app.web.api_errors import error_responses
from app.web.dashboard import PostedStudyForm, study_form_page
from app.web.deps import CsrfChecked, CurrentExperimenter, session_factory
from app.web.schemas import ProtocolCheck

router = APIRouter(prefix="/dashboard", tags=["dashboard"])

Id = Annotated[int, PathParam(ge=1, le=MAX_ROW_ID)]


@router.get("/studies/{study_id}/edit", response_class=HTMLResponse)
def edit_page(request: Request, experimenter: CurrentExperimenter, study_id: Id) -> Response:
    """The study form filled with the study's options."""
    check_study(request, experimenter, study_id, change=True)
    study = studies.get_study(session_factory(request), study_id)
    return study_form_page(request, experimenter, studies.form_of(study), {}, study=study)


@router.post("/studies/{study_id}/edit", response_class=HTMLResponse, dependencies=[CsrfChecked])
def edit_study(request: Request, experimenter: CurrentExperimenter, study_id: Id, form: PostedStudyForm) -> Response:
    """Apply the edit (each change logged) and go back to the study page; a bad or refused field
    gives the edit page again (422) naming it."""
    check_study(request, experimenter, study_id, change=True)
    factory = session_factory(request)
    try:
        studies.edit_study(factory, study_id, form, experimenter.id, experimenter.username)
    except StudyValidationError as error:
        study = studies.get_study(factory, study_id)
        return study_form_page(request, experimenter, form, error.errors, status_code=422, study=study)
    return RedirectResponse(f"/dashboard/studies/{study_id}#changes", status_code=303)


@router.post("/studies/{study_id}/preview", response_class=HTMLResponse, dependencies=[CsrfChecked], status_code=303)
def preview(
    request: Request,
    experimenter: CurrentExperimenter,
    study_id: Id,
    algorithm: Annotated[str, Form(max_length=16)] = "",
) -> RedirectResponse:
    """A new preview session of the study's current settings; to its participant page."""
    check_study(request, experimenter, study_id, change=True)
    token = studies.create_preview(session_factory(request), study_id, algorithm or None)
    return RedirectResponse(f"/s/{token}", status_code=303)


@router.post(
    "/studies/{study_id}/previews/delete", response_class=HTMLResponse, dependencies=[CsrfChecked], status_code=303
)
def delete_previews(
    request: Request,
    experimenter: CurrentExperimenter,
    study_id: Id,
    session_id: Annotated[int | None, Form(ge=1, le=MAX_ROW_ID)] = None,
) -> RedirectResponse:
    """Delete one preview session of the study (``session_id``) or all of them."""
    check_study(request, experimenter, study_id, change=True)
    studies.delete_previews(session_factory(request), study_id, session_id)
    return RedirectResponse(f"/dashboard/studies/{study_id}#previews", status_code=303)


def writer_only(experimenter: CurrentExperimenter) -> None:
    """403 for a viewer, before the body is read."""
    check_writer(experimenter)


class ProtocolText(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)

    protocol: str = Field(max_length=2 * MAX_SPEC_LENGTH)


@router.post(
    "/api/protocol/check",
    response_model=ProtocolCheck,
    dependencies=[Depends(writer_only), CsrfChecked],  # logged out: 401 before the CSRF check
    responses=error_responses(401, 403, 422),
)
def check_protocol(body: ProtocolText) -> dict[str, Any]:
    """The server's verdict on a protocol's JSON text, with the messages the study form would
    give, and its consent and debrief texts rendered as the participant pages render them."""
    try:
        spec = parse_protocol_text(body.protocol)
    except ProtocolSpecError as error:
        return {"valid": False, "errors": error.errors, "message": str(error), "consent_html": "", "debrief_html": ""}
    consent, debrief = (spec.consent_text, spec.debrief_text) if spec else ("", "")
    return {
        "valid": True,
        "errors": [],
        "message": "",
        "consent_html": render_markdown(consent),
        "debrief_html": render_markdown(debrief),
    }
