"""The error responses of the JSON API as the OpenAPI schema documents them.

Every error of the JSON API has the body ``{"detail": "one-line message"}`` (app/web/app.py turns
validation errors into one line as well), so routes declare their possible error statuses with
``responses=error_responses(404, 422)`` and the schema says what clients really get.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel

DESCRIPTIONS = {
    401: "Not logged in",
    404: "No such resource",
    409: "Conflicts with the resource's current state",
    413: "Request body too large",
    422: "Invalid request",
    429: "Too many requests; retry after Retry-After seconds",
    503: "The database is busy; retry",
}


class ErrorBody(BaseModel):
    """``{"detail": "one-line message"}``."""

    detail: str


def error_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """The ``responses=`` argument of a route that can answer with these error statuses."""
    return {status: {"model": ErrorBody, "description": DESCRIPTIONS[status]} for status in statuses}
