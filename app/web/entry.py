"""The study entry link ``/join/{key}``: one URL for every recruit (app.services.studies.entry)."""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import HTMLResponse, RedirectResponse, Response

from app.languages import SOURCE_LANGUAGE
from app.services import studies
from app.web.deps import Manager
from app.web.messages import page_messages
from app.web.templates import TEMPLATES

router = APIRouter()

ENTRY_COOKIE = "jpal_entry"
ENTRY_COOKIE_MAX_AGE = 30 * 24 * 3600  # a participant may come back to the study for a month


@router.get("/join/{key}", response_class=HTMLResponse, tags=["participant"], status_code=303)
def join(request: Request, key: str, manager: Manager) -> Response:
    """A new session (or the arrival's own one) and a redirect to its page; a page that says
    so when the study is paused, closed or full (200), the session is already completed (200),
    the id's session is held by another browser (403), the study needs a recruitment id (400),
    or the client has made too many sessions (429 with Retry-After); 404 for an unknown key."""
    try:
        arrival = studies.join_study(
            manager.session_factory, key, request.query_params, request.cookies.get(ENTRY_COOKIE), _client(request)
        )
    except studies.EntryNotFound:
        return _page(request, "not_found", "", None, None, SOURCE_LANGUAGE, status_code=404)
    if arrival.kind == "session":
        assert arrival.token is not None
        response = RedirectResponse(f"/s/{arrival.token}", status_code=303)
        response.set_cookie(
            ENTRY_COOKIE,
            arrival.token,
            max_age=ENTRY_COOKIE_MAX_AGE,
            path=f"/join/{key}",  # sent to this study's entry link only
            httponly=True,
            samesite="lax",
            secure=request.url.scheme == "https" or request.app.state.settings.base_url.startswith("https://"),
        )
        response.headers["Cache-Control"] = "no-store"
        return response
    state = arrival.reason if arrival.kind == "unavailable" else arrival.kind
    page = _page(
        request,
        state or "unavailable",
        arrival.study_name,
        arrival.completion_code,
        arrival.redirect_url,
        arrival.language,
        status_code=_REFUSED_STATUS.get(arrival.kind, 200),
    )
    if arrival.retry_after is not None:
        page.headers["Retry-After"] = str(arrival.retry_after)
    return page


_REFUSED_STATUS = {"elsewhere": 403, "no_id": 400, "busy": 429}


def _client(request: Request) -> str:
    """The client's address: uvicorn's, which is the forwarded one only from the proxies named
    by `jpal serve --forwarded-allow-ips` (a header from anyone else is not believed)."""
    return request.client.host if request.client else "unknown"


def _page(
    request: Request,
    state: str,
    study_name: str,
    code: str | None,
    redirect_url: str | None,
    language: str,
    status_code: int = 200,
) -> HTMLResponse:
    context = {"entry_state": state, "study_name": study_name, "completion_code": code, "redirect_url": redirect_url}
    response = TEMPLATES.TemplateResponse(
        request, "entry.html", {**page_messages(language), **context}, status_code=status_code
    )
    response.headers["Cache-Control"] = "no-store"
    return response
