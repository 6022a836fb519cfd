"""Experimenter authentication for the dashboard: a signed session cookie and CSRF tokens.

The session cookie holds the logged-in experimenter's id and this browser session's CSRF token;
the dependencies that read them (``CurrentExperimenter``, ``CsrfChecked``) are in
``app.web.deps``.
"""

from __future__ import annotations

import secrets
from urllib.parse import quote

from fastapi import Request

from app.db.models import Experimenter

SESSION_USER_KEY = "experimenter_id"
SESSION_CSRF_KEY = "csrf"


class LoginRequired(Exception):
    """Raised for an HTML page without a login; the app turns it into a redirect."""

    def __init__(self, next_path: str) -> None:
        super().__init__(next_path)
        self.location = f"/login?next={quote(next_path, safe='/')}"


def log_in(request: Request, experimenter: Experimenter) -> None:
    request.session.clear()  # a fresh session (and CSRF token) at every login
    request.session[SESSION_USER_KEY] = experimenter.id


def log_out(request: Request) -> None:
    request.session.clear()


def csrf_token(request: Request) -> str:
    """This browser session's CSRF token (created on first use), for hidden form fields."""
    token = request.session.get(SESSION_CSRF_KEY)
    if not isinstance(token, str):
        token = secrets.token_urlsafe(32)
        request.session[SESSION_CSRF_KEY] = token
    return token
