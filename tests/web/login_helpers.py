"""Log a TestClient in as an experimenter without the /login form (tests only).

``log_in_as(client)`` creates an ``Experimenter`` row directly, mounts ``/__test_login`` on the
client's app (once) and calls it; the route logs the browser session in with
``app.web.auth.log_in`` and answers with the session's CSRF token, which is returned.
"""

from __future__ import annotations

from fastapi import FastAPI, HTTPException, Request
from fastapi.testclient import TestClient

from app.db.models import Experimenter
from app.web.auth import csrf_token, log_in

TEST_LOGIN_PATH = "/__test_login"


def _test_login(request: Request, experimenter_id: int) -> dict[str, str]:
    with request.app.state.session_factory() as db:
        experimenter = db.get(Experimenter, experimenter_id)
    if experimenter is None:
        raise HTTPException(status_code=404, detail="no such experimenter")
    log_in(request, request.app.state.session_factory, experimenter)
    return {"csrf": csrf_token(request)}


def mount_test_login(app: FastAPI) -> None:
    """Add the test-only login route to ``app`` unless it is there already."""
    if not any(getattr(route, "path", None) == TEST_LOGIN_PATH for route in app.router.routes):
        app.add_api_route(TEST_LOGIN_PATH, _test_login, methods=["GET"])


def create_experimenter(app: FastAPI, username: str = "experimenter", role: str = "admin") -> Experimenter:
    """An account row with ``role`` (default admin: it sees every study); its password hash is a
    placeholder, so this account cannot use /login."""
    with app.state.session_factory() as db, db.begin():
        experimenter = Experimenter(username=username, password_hash="test-only, not a hash", role=role)
        db.add(experimenter)
        db.flush()
        db.expunge(experimenter)
    return experimenter


def log_in_as(client: TestClient, username: str = "experimenter", role: str = "admin") -> str:
    """Log ``client`` in as a new account ``username`` with ``role``; returns the session's CSRF token."""
    app = client.app
    assert isinstance(app, FastAPI)
    mount_test_login(app)
    experimenter = create_experimenter(app, username, role)
    response = client.get(TEST_LOGIN_PATH, params={"experimenter_id": experimenter.id})
    assert response.status_code == 200, response.text
    token: str = response.json()["csrf"]
    return token
