"""One error vocabulary (app/errors.py) raised by the services, one mapping to HTTP statuses in
the web layer: each named error keeps the status it had, and no service module knows a status."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from app.errors import AppError, Conflict, Invalid, NotFound, StudyNotFound, Unavailable
from app.services.data.export import UnknownStudy
from app.services.data.replay import AnswerCountOutOfRange
from app.services.participant import InvalidAnswer, QueryOutOfOrder, SessionBroken, SessionClosed, SessionNotFound
from app.services.simulation.ray_backend import RayUnavailable
from app.services.simulation.runs import RunError, RunnerBusy, RunNotFound
from app.services.studies.form import StudyValidationError
from app.services.studies.monitor import SessionFinished
from app.web.api_errors import status_of

SERVICES = Path(__file__).resolve().parents[2] / "app" / "services"
HTTP_CLIENT = "bot.py"  # plays a session through the HTTP API: it reads the statuses it receives


@pytest.mark.parametrize(
    ("error", "status"),
    [
        (SessionNotFound("x"), 404),
        (QueryOutOfOrder("x"), 409),
        (SessionClosed("x"), 409),
        (InvalidAnswer("x"), 422),
        (SessionBroken("x"), 409),
        (StudyNotFound("x"), 404),
        (SessionFinished("x"), 409),
        (AnswerCountOutOfRange("x"), 422),
        (RunError("x"), 422),
        (RunNotFound("x"), 404),
        (RunnerBusy("x"), 409),
        (UnknownStudy("x"), 404),
        (StudyValidationError({"name": "x"}), 422),
        (RayUnavailable("x"), 503),
    ],
)
def test_each_named_error_maps_to_its_status(error, status):
    assert status_of(error) == status


def test_the_kinds_map_to_their_statuses_and_a_kindless_error_to_400():
    assert [status_of(kind("x")) for kind in (NotFound, Conflict, Invalid, Unavailable)] == [404, 409, 422, 503]
    assert status_of(AppError("x")) == 400


def test_run_errors_are_still_run_errors():
    assert isinstance(RunNotFound("x"), RunError) and isinstance(RunnerBusy("x"), RunError)


def service_modules() -> list[Path]:
    return sorted(SERVICES.rglob("*.py"))


@pytest.mark.parametrize("path", service_modules(), ids=lambda p: str(p.relative_to(SERVICES)))
def test_no_service_module_knows_http(path):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import | ast.ImportFrom):
            names = [node.module or ""] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
            assert not any(n.split(".")[0] in ("fastapi", "starlette", "http") for n in names), names
            assert not any(n.startswith("app.web") for n in names), names
        if isinstance(node, ast.ClassDef):
            assigned = [
                t.id for s in node.body if isinstance(s, ast.Assign) for t in s.targets if isinstance(t, ast.Name)
            ]
            assert "status_code" not in assigned, node.name
    if path.name != HTTP_CLIENT:
        assert "status_code" not in path.read_text(encoding="utf-8")
