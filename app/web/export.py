"""CSV downloads for experimenters: sessions, events and the codebook, of one study or of all.

The body is streamed: rows are read from the database in batches and sent as they are written.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated

from fastapi import APIRouter, HTTPException, Request
from fastapi import Path as PathParam
from fastapi.responses import StreamingResponse

from app.db import MAX_ROW_ID
from app.services import export
from app.web.auth import CurrentExperimenter, session_factory

router = APIRouter(prefix="/dashboard", tags=["dashboard"])

Id = Annotated[int, PathParam(ge=1, le=MAX_ROW_ID)]


class ExportFile(StrEnum):
    sessions = "sessions"
    events = "events"
    robot_moves = "robot_moves"
    codebook = "codebook"


def csv_download(request: Request, name: ExportFile, study_id: int | None) -> StreamingResponse:
    """A streamed CSV attachment of one export file."""
    factory = session_factory(request)
    columns, source = export.export_files(factory, study_id)[f"{name.value}.csv"]
    filename = f"{name.value}.csv" if study_id is None else f"study-{study_id}-{name.value}.csv"
    return StreamingResponse(
        export.csv_chunks(columns, source()),
        media_type="text/csv; charset=utf-8",
        headers={"Content-Disposition": f'attachment; filename="{filename}"', "Cache-Control": "no-store"},
    )


@router.get("/studies/{study_id}/export/{name}.csv")
def study_export(request: Request, study_id: Id, name: ExportFile, _: CurrentExperimenter) -> StreamingResponse:
    """sessions.csv, events.csv or codebook.csv of one study."""
    try:
        export.study_label(session_factory(request), study_id)
    except export.UnknownStudy as error:
        raise HTTPException(status_code=404, detail=str(error)) from error
    return csv_download(request, name, study_id)


@router.get("/export/{name}.csv")
def all_studies_export(request: Request, name: ExportFile, _: CurrentExperimenter) -> StreamingResponse:
    """sessions.csv, events.csv or codebook.csv of every study."""
    return csv_download(request, name, None)
