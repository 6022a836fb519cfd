"""Experimenter authentication for the dashboard: a signed cookie holding a session id that
maps to a stored login (app.services.dashboard_sessions, so logout and revocation really end
it), and CSRF tokens.

Dashboard pages call ``CurrentExperimenter`` (an ``Annotated`` dependency): without a login, an
HTML page redirects to ``/login?next=...`` and a JSON endpoint under ``/dashboard/api/`` answers
401. Every state-changing form carries ``csrf_token`` (``csrf_token(request)`` in templates) and
its route depends on ``verify_csrf``; JSON POSTs may send the token as ``X-CSRF-Token`` instead.
"""

from __future__ import annotations

import secrets
from typing import Annotated
from urllib.parse import quote

from fastapi import Depends, HTTPException, Request
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import Experimenter
from app.services import dashboard_sessions

SESSION_ID_KEY = "sid"
SESSION_CSRF_KEY = "csrf"
API_PREFIX = "/dashboard/api/"


class LoginRequired(Exception):
    """Raised for an HTML page without a login; the app turns it into a redirect."""

    def __init__(self, next_path: str) -> None:
        super().__init__(next_path)
        self.location = f"/login?next={quote(next_path, safe='/')}"


def session_factory(request: Request) -> sessionmaker[Session]:
    factory: sessionmaker[Session] = request.app.state.session_factory
    return factory


def require_experimenter(request: Request) -> Experimenter:
    session_id = request.session.get(SESSION_ID_KEY)
    experimenter = None
    if isinstance(session_id, str):
        experimenter = dashboard_sessions.resolve(session_factory(request), session_id)
    if experimenter is None:
        request.session.pop(SESSION_ID_KEY, None)
        if request.url.path.startswith(API_PREFIX):
            raise HTTPException(status_code=401, detail="log in first")
        raise LoginRequired(request.url.path + (f"?{request.url.query}" if request.url.query else ""))
    return experimenter


CurrentExperimenter = Annotated[Experimenter, Depends(require_experimenter)]


def log_in(request: Request, experimenter: Experimenter) -> None:
    log_out(request)  # a fresh session (and CSRF token) at every login
    request.session[SESSION_ID_KEY] = dashboard_sessions.start(session_factory(request), experimenter.id)


def log_out(request: Request) -> None:
    """End the stored login (a copy of the cookie opens nothing any more) and clear the cookie."""
    session_id = request.session.get(SESSION_ID_KEY)
    if isinstance(session_id, str):
        dashboard_sessions.end(session_factory(request), session_id)
    request.session.clear()


def csrf_token(request: Request) -> str:
    """This browser session's CSRF token (created on first use), for hidden form fields."""
    token = request.session.get(SESSION_CSRF_KEY)
    if not isinstance(token, str):
        token = secrets.token_urlsafe(32)
        request.session[SESSION_CSRF_KEY] = token
    return token


async def verify_csrf(request: Request) -> None:
    """Refuse (403) a state-changing request whose CSRF token is missing or wrong."""
    expected = request.session.get(SESSION_CSRF_KEY)
    sent = request.headers.get("x-csrf-token")
    if sent is None and request.headers.get("content-type", "").startswith(
        ("application/x-www-form-urlencoded", "multipart/form-data")
    ):
        form = await request.form()
        value = form.get("csrf_token")
        sent = value if isinstance(value, str) else None
    if not isinstance(expected, str) or sent is None or not secrets.compare_digest(expected, sent):
        raise HTTPException(status_code=403, detail="missing or wrong CSRF token; reload the page and try again")


CsrfChecked = Depends(verify_csrf)
