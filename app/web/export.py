"""CSV downloads for experimenters: sessions, events and the codebook, of one study or of all.

The body is streamed: rows are read from the database in batches and sent as they are written.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request
from fastapi import Path as PathParam
from fastapi.responses import StreamingResponse
from sqlalchemy.orm import Session, sessionmaker

from app.db import MAX_ROW_ID
from app.services import data
from app.web.access import check_admin, check_study
from app.web.api_errors import error_responses
from app.web.deps import CurrentExperimenter, DbFactory

router = APIRouter(prefix="/dashboard", tags=["dashboard"])

Id = Annotated[int, PathParam(ge=1, le=MAX_ROW_ID)]
CSV_RESPONSE: dict[int | str, dict[str, Any]] = {
    200: {"content": {"text/csv": {"schema": {"type": "string"}}}, "description": "A CSV file"}
}


class ExportFile(StrEnum):
    sessions = "sessions"
    events = "events"
    answers = "answers"
    quality = "quality"
    robot_moves = "robot_moves"
    questionnaire = "questionnaire"
    codebook = "codebook"


def csv_download(factory: sessionmaker[Session], name: ExportFile, study_id: int | None) -> StreamingResponse:
    """A streamed CSV attachment of one export file."""
    columns, source = data.export_files(factory, study_id)[f"{name.value}.csv"]
    filename = f"{name.value}.csv" if study_id is None else f"study-{study_id}-{name.value}.csv"
    return StreamingResponse(
        data.csv_chunks(columns, source()),
        media_type="text/csv; charset=utf-8",
        headers={"Content-Disposition": f'attachment; filename="{filename}"', "Cache-Control": "no-store"},
    )


@router.get(
    "/studies/{study_id}/export/{name}.csv",
    response_class=StreamingResponse,
    responses={**CSV_RESPONSE, **error_responses(404, 422)},
)
def study_export(
    request: Request,
    factory: DbFactory,
    study_id: Id,
    name: ExportFile,
    experimenter: CurrentExperimenter,
    preview: Annotated[Literal["include"] | None, Query(description="include: with the preview sessions")] = None,
) -> StreamingResponse:
    """sessions.csv, events.csv or codebook.csv of one study (any role that may read it);
    ``?preview=include`` adds the experimenter's preview sessions (label "preview") to sessions.csv
    and events.csv, which leave them out otherwise, as every other file does."""
    check_study(request, experimenter, study_id)
    data.study_label(factory, study_id)  # UnknownStudy (404) before the download starts
    if preview and name in (ExportFile.sessions, ExportFile.events):
        return _with_previews(factory, name, study_id)
    return csv_download(factory, name, study_id)


def _with_previews(factory: sessionmaker[Session], name: ExportFile, study_id: int) -> StreamingResponse:
    columns, _ = data.export_files(factory, study_id)[f"{name.value}.csv"]
    records = data.session_records if name is ExportFile.sessions else data.event_records
    return StreamingResponse(
        data.csv_chunks(columns, records(factory, study_id, include_preview=True)),
        media_type="text/csv; charset=utf-8",
        headers={
            "Content-Disposition": f'attachment; filename="study-{study_id}-{name.value}-with-previews.csv"',
            "Cache-Control": "no-store",
        },
    )


@router.get(
    "/export/{name}.csv", response_class=StreamingResponse, responses={**CSV_RESPONSE, **error_responses(403, 422)}
)
def all_studies_export(factory: DbFactory, name: ExportFile, experimenter: CurrentExperimenter) -> StreamingResponse:
    """sessions.csv, events.csv or codebook.csv of every study (admins only)."""
    check_admin(experimenter)
    return csv_download(factory, name, None)
