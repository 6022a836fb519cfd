"""``/``: the front page, what this server is and links to the login, the API docs and the health
check. It shows no study data and needs no login (a newcomer's first request lands here)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse

from app.resources import version
from app.web.templates import TEMPLATES

router = APIRouter(tags=["ops"])


@router.get("/", response_class=HTMLResponse)
def front_page(request: Request) -> HTMLResponse:
    """The front page (links to /login, /docs and /health, and the version)."""
    # no CSRF token: the page has no form, and so sets no cookie
    context = {"experimenter": None, "csrf": "", "version": version()}
    return TEMPLATES.TemplateResponse(request, "front.html", context)
