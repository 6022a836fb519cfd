"""The FastAPI application: participant pages and JSON API (experimenter dashboard to come)."""

from __future__ import annotations

import logging
import secrets
import time
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import OperationalError
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.middleware.base import BaseHTTPMiddleware, RequestResponseEndpoint
from starlette.middleware.sessions import SessionMiddleware
from starlette.responses import Response
from starlette.types import ASGIApp

from app.config import Settings, get_settings
from app.db.engine import make_engine, make_session_factory
from app.services.login_limits import LoginRateLimiter
from app.services.sessions import SessionError, SessionManager
from app.web import analysis, dashboard, export, login, participant, replay, robot
from app.web.auth import LoginRequired
from app.web.limits import BodySizeLimit

logger = logging.getLogger(__name__)
PROJECT_ROOT = Path(__file__).resolve().parents[2]
STATIC_DIR = PROJECT_ROOT / "static"

SECURITY_HEADERS = {
    "Content-Security-Policy": (
        "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
        "connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'self'"
    ),
    "X-Content-Type-Options": "nosniff",
    # Participant links carry their token in the path: never leak it to other sites.
    "Referrer-Policy": "no-referrer",
    "X-Frame-Options": "DENY",
}


WORKER_HEADER = "X-Jpal-Worker"


class ResponseHeaders(BaseHTTPMiddleware):
    """Security headers on every response, the server's own time as ``Server-Timing`` (what
    benchmarks/answer_latency.py reads), and which server process answered as ``X-Jpal-Worker``:
    a random name per process (no pid, nothing about the host), for tests and logs of
    ``jpal serve --workers N``."""

    def __init__(self, app: ASGIApp, worker: str) -> None:
        super().__init__(app)
        self.worker = worker

    async def dispatch(self, request: Request, call_next: RequestResponseEndpoint) -> Response:
        started = time.perf_counter()
        response = await call_next(request)
        for name, value in SECURITY_HEADERS.items():
            response.headers.setdefault(name, value)
        response.headers["Server-Timing"] = f"app;dur={(time.perf_counter() - started) * 1000:.2f}"
        response.headers[WORKER_HEADER] = self.worker
        return response


def _one_line_validation_error(_request: Request, error: Exception) -> JSONResponse:
    assert isinstance(error, RequestValidationError)
    problems = []
    for item in error.errors():
        where = ".".join(str(part) for part in item.get("loc", ()) if part != "body")
        problems.append(f"{where}: {item.get('msg')}" if where else str(item.get("msg")))
    return JSONResponse(status_code=422, content={"detail": "; ".join(problems) or "invalid request"})


async def _http_error(request: Request, error: Exception) -> Response:
    """FastAPI's own answer, except for a body that is not UTF-8 JSON at all: 422, as any other
    malformed body (FastAPI says 400 "There was an error parsing the body")."""
    assert isinstance(error, StarletteHTTPException)
    if error.status_code == 400 and isinstance(error.__cause__, ValueError):
        return JSONResponse(status_code=422, content={"detail": "body: not valid JSON (UTF-8)"})
    return await http_exception_handler(request, error)


def _domain_error(_request: Request, error: Exception) -> JSONResponse:
    assert isinstance(error, SessionError)
    return JSONResponse(status_code=error.status_code, content={"detail": str(error)})


def _database_busy(_request: Request, _error: Exception) -> JSONResponse:
    # Nothing was committed: the client may repeat the same request (answers are idempotent).
    return JSONResponse(
        status_code=503,
        content={"detail": "the database is busy; please retry in a moment"},
        headers={"Retry-After": "2"},
    )


def _internal_error(request: Request, error: Exception) -> JSONResponse:
    # Any other failure: nothing half-done is kept (a failed answer is not stored, or is stored
    # whole), so the client may repeat the request. Uvicorn logs the traceback after this.
    route = getattr(request.scope.get("route"), "path", "?")  # the template: never log a token
    logger.error("%s %s failed: %r", request.method, route, error)
    return JSONResponse(status_code=500, content={"detail": "internal error; please retry"})


def _login_redirect(_request: Request, error: Exception) -> RedirectResponse:
    assert isinstance(error, LoginRequired)
    return RedirectResponse(error.location, status_code=303)


def create_app(settings: Settings | None = None, manager: SessionManager | None = None) -> FastAPI:
    settings = settings or get_settings()
    if manager is None:
        manager = SessionManager(make_session_factory(make_engine(settings.sqlalchemy_url())))
    app = FastAPI(title="JPAL-HA Lab", version="0.1.0")
    app.state.settings = settings
    app.state.manager = manager
    app.state.session_factory = manager.session_factory
    app.state.login_limiter = LoginRateLimiter(manager.session_factory)
    app.add_middleware(
        SessionMiddleware,
        secret_key=settings.cookie_secret(),
        session_cookie="jpal_session",
        same_site="lax",
        https_only=settings.base_url.startswith("https://"),
        max_age=12 * 3600,
    )
    app.state.worker = secrets.token_hex(4)
    app.add_middleware(ResponseHeaders, worker=app.state.worker)
    app.add_middleware(BodySizeLimit)  # outermost: nothing reads a body before it
    app.add_exception_handler(RequestValidationError, _one_line_validation_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    app.add_exception_handler(SessionError, _domain_error)
    app.add_exception_handler(LoginRequired, _login_redirect)
    app.add_exception_handler(OperationalError, _database_busy)
    app.add_exception_handler(Exception, _internal_error)
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    app.include_router(participant.router)
    app.include_router(analysis.router)
    app.include_router(export.router)
    app.include_router(replay.router)
    app.include_router(login.router)
    app.include_router(dashboard.router)
    app.include_router(robot.router)

    @app.get("/health", tags=["ops"])
    async def health() -> dict[str, str]:
        # async: answered on the event loop, not queued behind training in the thread pool
        return {"status": "ok"}

    return app


def app_from_environment() -> FastAPI:
    """One server worker's app (``jpal serve --workers N`` has uvicorn call this in each worker
    process): settings from the ``JPAL_*`` environment, its own engine, agent cache and caches.
    The parent process has already migrated the database and made the cookie secret."""
    import torch

    torch.set_num_threads(1)  # as `jpal serve`: one intra-op thread per training request
    return create_app(get_settings())
