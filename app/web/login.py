"""Experimenter login and logout (GET/POST /login, POST /logout).

A wrong name or password shows the login page again with a generic message and status 401.
After a login the browser goes to ``next`` if it is a same-site path, else to /dashboard.
"""

from __future__ import annotations

from typing import Annotated
from urllib.parse import urlsplit

from fastapi import APIRouter, Form, Query, Request
from fastapi.responses import HTMLResponse, RedirectResponse
from starlette.concurrency import run_in_threadpool
from starlette.responses import Response

from app.services.accounts import authenticate
from app.web.auth import csrf_token, log_in, log_out
from app.web.deps import CsrfChecked, DbFactory
from app.web.limits import login_keys, login_limiter, too_many_logins
from app.web.templates import TEMPLATES

router = APIRouter(tags=["dashboard"])

DEFAULT_NEXT = "/dashboard"
LOGIN_FAILED = "Wrong user name or password."


def safe_next(value: str | None) -> str:
    """``value`` if it is a path on this site (``/...``, not ``//host`` or ``/\\host``), else
    /dashboard: a login never redirects to another site."""
    if not value or len(value) > 2000 or not value.startswith("/") or value.startswith("//"):
        return DEFAULT_NEXT
    if "\\" in value or any(ord(c) < 32 or ord(c) == 127 for c in value):
        return DEFAULT_NEXT
    parts = urlsplit(value)
    return DEFAULT_NEXT if parts.scheme or parts.netloc else value


def _login_page(
    request: Request, next_path: str, error: str | None = None, username: str = "", status_code: int = 401
) -> HTMLResponse:
    context = {
        "experimenter": None,
        "csrf": csrf_token(request),
        "next": safe_next(next_path),
        "error": error,
        "username": username,
    }
    return TEMPLATES.TemplateResponse(request, "login.html", context, status_code=status_code if error else 200)


@router.get("/login", response_class=HTMLResponse)
def login_page(request: Request, next_path: Annotated[str, Query(alias="next", max_length=2000)] = "") -> Response:
    """The login form (it carries a CSRF token from the first visit on)."""
    return _login_page(request, next_path)


@router.post("/login", response_class=HTMLResponse, dependencies=[CsrfChecked])
async def login(  # nosec B107 # the empty default stands for a missing form field, not a password
    request: Request,
    factory: DbFactory,
    username: Annotated[str, Form(max_length=200)] = "",
    password: Annotated[str, Form(max_length=2000)] = "",
    next_path: Annotated[str, Form(alias="next", max_length=2000)] = "",
) -> Response:
    """Check the password; on success start a fresh session and go to ``next``. After too many
    failed logins for the name from this address, refuse (429) without checking; an account
    under attack from many addresses is answered more slowly, never refused."""
    limiter = login_limiter(request)
    pair, name = login_keys(request, username.strip())
    attempt = await run_in_threadpool(limiter.start, [pair], slowed=name)  # counted as failed until it succeeds
    if attempt.retry_after is not None:
        refused = _login_page(
            request, next_path, too_many_logins(attempt.retry_after), username.strip(), status_code=429
        )
        refused.headers["Retry-After"] = str(attempt.retry_after)
        return refused
    if attempt.delay:
        await limiter.sleep(attempt.delay)  # on the event loop: a slowed attacker holds no thread
    experimenter = await run_in_threadpool(authenticate, factory, username.strip(), password)
    if experimenter is None:
        return _login_page(request, next_path, LOGIN_FAILED, username.strip())
    await run_in_threadpool(limiter.succeeded, attempt)
    await run_in_threadpool(log_in, request, factory, experimenter)
    return RedirectResponse(safe_next(next_path), status_code=303)


@router.post(
    "/logout",
    dependencies=[CsrfChecked],
    response_class=RedirectResponse,
    status_code=303,
    responses={303: {"description": "To the login page"}},
)
def logout(request: Request, factory: DbFactory) -> RedirectResponse:
    """End the experimenter's session (its stored login too)."""
    log_out(request, factory)
    return RedirectResponse("/login", status_code=303)
