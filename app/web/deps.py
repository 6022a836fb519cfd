"""What routes get from the app, as ``Annotated`` dependencies: the session manager, the
database session factory, the logged-in experimenter, the CSRF check, and the app's long-lived
helpers (the policy replayer, the simulation runner).

Dashboard pages take ``CurrentExperimenter``: without a login, an HTML page redirects to
``/login?next=...`` and a JSON endpoint under ``/dashboard/api/`` answers 401. Every
state-changing form carries ``csrf_token`` (``csrf_token(request)`` in ``app.web.auth``) and its
route lists ``CsrfChecked`` in its dependencies; JSON POSTs may send the token as
``X-CSRF-Token`` instead.
"""

from __future__ import annotations

import secrets
import threading
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import Experimenter
from app.services import accounts
from app.services.data import PolicyReplayer
from app.services.participant import SessionManager
from app.services.simulation import DashboardRunner
from app.web.auth import SESSION_CSRF_KEY, SESSION_ID_KEY, LoginRequired

API_PREFIX = "/dashboard/api/"
_helpers_guard = threading.Lock()


async def get_manager(request: Request) -> SessionManager:
    # async: FastAPI runs a plain function dependency in its thread pool, a thread hop (and a
    # wake-up of the event loop) per request for reading one attribute
    manager: SessionManager = request.app.state.manager
    return manager


def session_factory(request: Request) -> sessionmaker[Session]:
    factory: sessionmaker[Session] = request.app.state.session_factory
    return factory


def require_experimenter(request: Request) -> Experimenter:
    """The experimenter of this browser's stored login (touched on use), else a redirect or 401."""
    session_id = request.session.get(SESSION_ID_KEY)
    experimenter = None
    if isinstance(session_id, str):
        experimenter = accounts.dashboard_session_user(session_factory(request), session_id)
    if experimenter is None:
        request.session.pop(SESSION_ID_KEY, None)
        if request.url.path.startswith(API_PREFIX):
            raise HTTPException(status_code=401, detail="log in first")
        raise LoginRequired(request.url.path + (f"?{request.url.query}" if request.url.query else ""))
    return experimenter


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


def get_replayer(request: Request) -> PolicyReplayer:
    """The app's policy replayer (made on first use; it caches replayed agents)."""
    state = request.app.state
    with _helpers_guard:
        replayer: PolicyReplayer | None = getattr(state, "replayer", None)
        if replayer is None:
            replayer = state.replayer = PolicyReplayer(session_factory(request))
    return replayer


def get_runner(request: Request) -> DashboardRunner:
    """This app's runner, made on first use; every use (at most every few seconds) marks runs
    failed whose server process stopped beating (it died, or a previous server left them)."""
    with _helpers_guard:
        runner: DashboardRunner | None = getattr(request.app.state, "simulation_runner", None)
        if runner is None:
            runner = DashboardRunner(session_factory(request))
            request.app.state.simulation_runner = runner
    runner.fail_stale_runs()
    return runner


Manager = Annotated[SessionManager, Depends(get_manager)]
DbFactory = Annotated[sessionmaker[Session], Depends(session_factory)]
CurrentExperimenter = Annotated[Experimenter, Depends(require_experimenter)]
CsrfChecked = Depends(verify_csrf)
Replayer = Annotated[PolicyReplayer, Depends(get_replayer)]
Runner = Annotated[DashboardRunner, Depends(get_runner)]
