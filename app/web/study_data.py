"""Downloads of a study's data beyond the plain CSVs: the bundle (zip with datapackage.json), the
preference records (JSONL) and the analysis page's tables (CSV). Experimenters only; streamed."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated

from fastapi import APIRouter, HTTPException, Request
from fastapi import Path as PathParam
from fastapi.responses import StreamingResponse

from app.db import MAX_ROW_ID
from app.services import bundle, export, preferences
from app.web.auth import CurrentExperimenter, session_factory

router = APIRouter(prefix="/dashboard", tags=["dashboard"])

Id = Annotated[int, PathParam(ge=1, le=MAX_ROW_ID)]


def known_study(request: Request, study_id: int) -> None:
    """404 unless the study exists."""
    try:
        export.study_label(session_factory(request), study_id)
    except export.UnknownStudy as error:
        raise HTTPException(status_code=404, detail=str(error)) from error


def attachment(body: Iterator[bytes] | Iterator[str], media_type: str, filename: str) -> StreamingResponse:
    return StreamingResponse(
        body,
        media_type=media_type,
        headers={"Content-Disposition": f'attachment; filename="{filename}"', "Cache-Control": "no-store"},
    )


@router.get("/studies/{study_id}/export/bundle.zip")
def study_bundle(request: Request, study_id: Id, _: CurrentExperimenter) -> StreamingResponse:
    """Every table of one study, its codebook, configuration and datapackage.json, in one zip."""
    known_study(request, study_id)
    chunks = bundle.bundle_chunks(session_factory(request), study_id)
    return attachment(chunks, "application/zip", f"study-{study_id}-bundle.zip")


@router.get("/export/bundle.zip")
def all_studies_bundle(request: Request, _: CurrentExperimenter) -> StreamingResponse:
    """The bundle of every study."""
    return attachment(bundle.bundle_chunks(session_factory(request)), "application/zip", "bundle.zip")


@router.get("/studies/{study_id}/export/preferences.jsonl")
def study_preferences(request: Request, study_id: Id, _: CurrentExperimenter) -> StreamingResponse:
    """One JSON record per accepted preference, justification or hypothetical answer (docs/data.md)."""
    known_study(request, study_id)
    records = preferences.preference_records(session_factory(request), study_id)
    return attachment(preferences.jsonl_chunks(records), "application/x-ndjson", f"study-{study_id}-preferences.jsonl")
