"""The errors of the JSON API: the one mapping from the app's error kinds (``app.errors``) to
HTTP statuses, and the error responses as the OpenAPI schema documents them.

Every error of the JSON API has the body ``{"detail": "one-line message"}`` (app/web/app.py turns
validation errors into one line as well), so routes declare their possible error statuses with
``responses=error_responses(404, 422)`` and the schema says what clients really get.
"""

from __future__ import annotations

from typing import Any

from fastapi import Request
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict

from app.errors import AppError, Conflict, Forbidden, Invalid, NotFound, TooSoon, Unavailable

DESCRIPTIONS = {
    401: "Not logged in",
    403: "The account's role may not do this",
    404: "No such resource",
    409: "Conflicts with the resource's current state",
    413: "Request body too large",
    422: "Invalid request",
    429: "Too many requests; retry after Retry-After seconds",
    503: "The database is busy; retry",
}
STATUS_OF_KIND: dict[type[AppError], int] = {
    Forbidden: 403,
    NotFound: 404,
    Conflict: 409,
    Invalid: 422,
    TooSoon: 429,
    Unavailable: 503,
}
UNKNOWN_KIND_STATUS = 400  # an AppError of no kind above: the request is at fault, but how is not said


class ErrorBody(BaseModel):
    """``{"detail": "one-line message"}``."""

    model_config = ConfigDict(extra="forbid")

    detail: str


def error_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """The ``responses=`` argument of a route that can answer with these error statuses."""
    return {status: {"model": ErrorBody, "description": DESCRIPTIONS[status]} for status in statuses}


def status_of(error: AppError) -> int:
    """The HTTP status of an error: that of the first kind in its class's method resolution
    order (``class RunNotFound(NotFound, RunError)`` is a 404, its ``RunError`` base a 422)."""
    for kind in type(error).__mro__:
        if kind in STATUS_OF_KIND:
            return STATUS_OF_KIND[kind]
    return UNKNOWN_KIND_STATUS


def app_error_response(_request: Request, error: Exception) -> JSONResponse:
    """The exception handler of every ``AppError`` a route lets through."""
    assert isinstance(error, AppError)
    headers = {"Retry-After": str(error.retry_after)} if isinstance(error, TooSoon) else None
    return JSONResponse(status_code=status_of(error), content={"detail": str(error)}, headers=headers)
