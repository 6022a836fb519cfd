"""Experimenter authentication for the dashboard: a signed cookie holding a session id that
maps to a stored login (app.services.accounts.dashboard_sessions, so logout and revocation really end
it), and CSRF tokens.

The session cookie holds the stored login's id and this browser session's CSRF token;
the dependencies that read them (``CurrentExperimenter``, ``CsrfChecked``) are in
``app.web.deps``.
"""

from __future__ import annotations

import secrets
from urllib.parse import quote

from fastapi import Request
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import Experimenter
from app.services import accounts

SESSION_ID_KEY = "sid"
SESSION_CSRF_KEY = "csrf"


class LoginRequired(Exception):
    """Raised for an HTML page without a login; the app turns it into a redirect."""

    def __init__(self, next_path: str) -> None:
        super().__init__(next_path)
        self.location = f"/login?next={quote(next_path, safe='/')}"


def log_in(request: Request, factory: sessionmaker[Session], experimenter: Experimenter) -> None:
    log_out(request, factory)  # a fresh session (and CSRF token) at every login
    request.session[SESSION_ID_KEY] = accounts.start_dashboard_session(factory, experimenter.id)


def log_out(request: Request, factory: sessionmaker[Session]) -> None:
    """End the stored login (a copy of the cookie opens nothing any more) and clear the cookie."""
    session_id = request.session.get(SESSION_ID_KEY)
    if isinstance(session_id, str):
        accounts.end_dashboard_session(factory, session_id)
    request.session.clear()


def csrf_token(request: Request) -> str:
    """This browser session's CSRF token (created on first use), for hidden form fields."""
    token = request.session.get(SESSION_CSRF_KEY)
    if not isinstance(token, str):
        token = secrets.token_urlsafe(32)
        request.session[SESSION_CSRF_KEY] = token
    return token
