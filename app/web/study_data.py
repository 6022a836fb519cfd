"""Downloads of a study's data beyond the plain CSVs: the bundle (zip with datapackage.json), the
preference records (JSONL) and the analysis page's tables (CSV). Experimenters only; streamed."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Request
from fastapi import Path as PathParam
from fastapi.responses import JSONResponse, StreamingResponse

from app.db import MAX_ROW_ID
from app.services import analysis, data, simulation
from app.web.access import check_admin, check_study
from app.web.analysis import GroupBy, RunsParam, parse_run_ids
from app.web.api_errors import error_responses
from app.web.deps import CurrentExperimenter, session_factory
from app.web.export import CSV_RESPONSE
from app.web.schemas import HumanModelFile

router = APIRouter(prefix="/dashboard", tags=["dashboard"])

Id = Annotated[int, PathParam(ge=1, le=MAX_ROW_ID)]
TableName = Annotated[str, PathParam(max_length=40)]


def _download(media_type: str, what: str, *errors: int) -> dict[int | str, dict[str, Any]]:
    """The ``responses=`` of a download: its media type in the OpenAPI schema, its errors."""
    ok: dict[int | str, dict[str, Any]] = {
        200: {"content": {media_type: {"schema": {"type": "string"}}}, "description": what}
    }
    return {**ok, **error_responses(*errors)}


ZIP = _download("application/zip", "A zip file", 403, 404, 422)
JSONL = _download("application/x-ndjson", "JSON Lines", 404, 422)
CSV = {**CSV_RESPONSE, **error_responses(404, 422)}


def known_study(request: Request, experimenter: CurrentExperimenter, study_id: int) -> None:
    """404 unless the study exists and the account may read it."""
    check_study(request, experimenter, study_id)
    data.study_label(session_factory(request), study_id)  # UnknownStudy: 404


def attachment(body: Iterator[bytes] | Iterator[str], media_type: str, filename: str) -> StreamingResponse:
    return StreamingResponse(
        body,
        media_type=media_type,
        headers={"Content-Disposition": f'attachment; filename="{filename}"', "Cache-Control": "no-store"},
    )


@router.get("/studies/{study_id}/export/bundle.zip", response_class=StreamingResponse, responses=ZIP)
def study_bundle(request: Request, study_id: Id, experimenter: CurrentExperimenter) -> StreamingResponse:
    """Every table of one study, its codebook, configuration and datapackage.json, in one zip."""
    known_study(request, experimenter, study_id)
    chunks = data.bundle_chunks(session_factory(request), study_id)
    return attachment(chunks, "application/zip", f"study-{study_id}-bundle.zip")


@router.get("/export/bundle.zip", response_class=StreamingResponse, responses=ZIP)
def all_studies_bundle(request: Request, experimenter: CurrentExperimenter) -> StreamingResponse:
    """The bundle of every study (admins only)."""
    check_admin(experimenter)
    return attachment(data.bundle_chunks(session_factory(request)), "application/zip", "bundle.zip")


@router.get("/studies/{study_id}/export/preferences.jsonl", response_class=StreamingResponse, responses=JSONL)
def study_preferences(request: Request, study_id: Id, experimenter: CurrentExperimenter) -> StreamingResponse:
    """One JSON record per accepted preference, justification or hypothetical answer (docs/data.md)."""
    known_study(request, experimenter, study_id)
    records = data.preference_records(session_factory(request), study_id)
    return attachment(data.jsonl_chunks(records), "application/x-ndjson", f"study-{study_id}-preferences.jsonl")


# ---- the analysis pages' tables as CSV ------------------------------------------------------


def _table_csv(tables: dict[str, analysis.Table], name: str, filename: str) -> StreamingResponse:
    if name not in tables:
        raise HTTPException(status_code=404, detail=f"no table {name!r}; tables: {', '.join(tables)}")
    columns, rows = tables[name]
    return attachment(data.csv_chunks(columns, rows), "text/csv; charset=utf-8", filename)


@router.get(
    "/studies/{study_id}/analysis/human-model.json",
    response_model=HumanModelFile,
    responses=error_responses(404, 409, 422),
)
def study_human_model_file(request: Request, study_id: Id, experimenter: CurrentExperimenter) -> JSONResponse:
    """The human model fitted from the study's finished sessions, as `jpal fit-human` writes it."""
    from app.resources import version
    from app.services.planning import study_human_model

    check_study(request, experimenter, study_id)
    factory = session_factory(request)
    overview = analysis.overview(factory, study_id)  # StudyNotFound: 404
    model = study_human_model(factory, overview.study.name, app_version=version())
    if model is None:
        raise HTTPException(409, "the study has no finished session to fit a human model from")  # 404: no study
    filename = f"study-{study_id}-human-model.json"
    return JSONResponse(model.as_json(), headers={"Content-Disposition": f'attachment; filename="{filename}"'})


@router.get("/studies/{study_id}/analysis/tables/{name}.csv", response_class=StreamingResponse, responses=CSV)
def study_analysis_table(
    request: Request, study_id: Id, name: TableName, experimenter: CurrentExperimenter
) -> StreamingResponse:
    """One table of a study's analysis page: summary, kruskal, dunn, quality, time_to_train or robot_times."""
    check_study(request, experimenter, study_id)
    factory = session_factory(request)
    analysis.overview(factory, study_id)  # StudyNotFound: 404
    groups, not_optimal = analysis.finished_groups(factory, study_id)
    tables = analysis.study_tables(factory, study_id, groups, not_optimal)
    return _table_csv(tables, name, f"study-{study_id}-{name}.csv")


@router.get("/analysis/tables/{name}.csv", response_class=StreamingResponse, responses=CSV)
def runs_analysis_table(
    request: Request, name: TableName, _: CurrentExperimenter, runs: RunsParam = None, by: GroupBy = "algorithm"
) -> StreamingResponse:
    """One table of the run comparison page (summary, kruskal or dunn) of ``runs``."""
    run_ids = parse_run_ids(runs)
    if not run_ids:
        raise HTTPException(status_code=422, detail="runs: give at least one run id")
    selected, trials = simulation.runs_with_trials(session_factory(request), run_ids)  # RunError: 404/422
    groups, not_optimal = simulation.trial_groups(selected, trials, by)
    return _table_csv(analysis.group_tables(groups, not_optimal=not_optimal), name, f"runs-{name}.csv")
