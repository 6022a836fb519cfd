"""The FastAPI application: the participant pages and their JSON API, the experimenter login and
dashboard (studies, live monitor, replay, export, simulation runs and analysis), the static files,
and the mapping of errors to responses (one-line ``{"detail": ...}`` bodies)."""

from __future__ import annotations

import logging
import secrets
import time

from fastapi import FastAPI, Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles
from sqlalchemy.exc import OperationalError
from starlette.datastructures import MutableHeaders
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.middleware.sessions import SessionMiddleware
from starlette.responses import Response
from starlette.routing import Match
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.config import Settings, get_settings
from app.db.engine import make_engine, make_session_factory
from app.errors import AppError
from app.resources import static_dir, version
from app.services.accounts import LoginRateLimiter
from app.services.participant import RateLimitedAnswers, SessionManager
from app.web import (
    analysis,
    api_docs,
    dashboard,
    entry,
    entry_dashboard,
    export,
    front,
    login,
    metrics,
    participant,
    planning,
    protocol,
    replay,
    robot,
    study_data,
    study_setup,
)
from app.web.access_log import AccessLog
from app.web.api_errors import app_error_response
from app.web.auth import LoginRequired
from app.web.draining import lifespan
from app.web.limits import BodySizeLimit
from app.web.schemas import Health

logger = logging.getLogger(__name__)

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
ROUTERS = (
    front.router,
    participant.router,
    entry.router,
    entry_dashboard.router,
    protocol.router,
    analysis.router,
    planning.router,
    export.router,
    study_data.router,
    replay.router,
    login.router,
    study_setup.router,
    dashboard.router,
    metrics.router,
    robot.router,
)


# Pages and JSON that hold tokens, completion codes, CSRF tokens or participant data: no cache
# (browser, proxy) may keep them.
NO_STORE_PREFIXES = ("/s/", "/api/sessions/", "/dashboard", "/login", "/logout")


class ResponseHeaders:
    """Pure ASGI middleware around the whole app (outside even Starlette's error middleware, see
    ``_App``), so every response gets them, a 413 or a 500 included: the security headers,
    ``Cache-Control: no-store`` on the sensitive paths, the server's own time as
    ``Server-Timing`` (what benchmarks/answer_latency.py reads), and which server process
    answered as ``X-Jpal-Worker``: a random name per process (no pid, nothing about the host),
    for tests and logs of ``jpal serve --workers N``."""

    def __init__(self, app: ASGIApp, worker: str) -> None:
        self.app = app
        self.worker = worker

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        no_store = str(scope.get("path", "")).startswith(NO_STORE_PREFIXES)

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = MutableHeaders(scope=message)
                for name, value in SECURITY_HEADERS.items():
                    headers.setdefault(name, value)
                if no_store:
                    headers["Cache-Control"] = "no-store"
                headers["Server-Timing"] = f"app;dur={(time.perf_counter() - started) * 1000:.2f}"
                headers[WORKER_HEADER] = self.worker
            await send(message)

        await self.app(scope, receive, send_with_headers)


class _App(FastAPI):
    """FastAPI with ``ResponseHeaders`` outermost: user middleware sits inside Starlette's
    ``ServerErrorMiddleware``, whose 500 replies would otherwise go out without the headers."""

    def build_middleware_stack(self) -> ASGIApp:
        # The access log just inside the headers, so it sees every reply (413s and 500s too).
        logged = AccessLog(super().build_middleware_stack(), worker=self.state.worker, routes=self.router.routes)
        return ResponseHeaders(logged, self.state.worker)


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
    if error.status_code == 400 and isinstance(error.__cause__, RecursionError):
        return JSONResponse(status_code=422, content={"detail": "body: JSON nested too deep"})
    if error.status_code == 400 and isinstance(error.__cause__, ValueError):
        return JSONResponse(status_code=422, content={"detail": "body: not valid JSON (UTF-8)"})
    if error.status_code == 404 and (target := _without_trailing_slash(request)) is not None:
        return RedirectResponse(target, status_code=307)
    return await http_exception_handler(request, error)


def _without_trailing_slash(request: Request) -> str | None:
    """The relative URL of ``/path`` for a request to ``/path/`` if a route serves it (Starlette's
    own slash redirect is off: it builds an absolute URL from the Host header)."""
    path = request.url.path
    if path == "/" or not path.endswith("/") or path.startswith("//"):
        return None
    stripped = path.rstrip("/")
    scope = {**request.scope, "path": stripped}
    if not any(route.matches(scope)[0] is not Match.NONE for route in request.app.router.routes):
        return None
    return stripped + (f"?{request.url.query}" if request.url.query else "")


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
    app = _App(
        title="JPAL-HA Lab", version=version(), redirect_slashes=False, docs_url=None, redoc_url=None, lifespan=lifespan
    )
    app.state.worker = secrets.token_hex(4)
    app.state.settings = settings
    manager.rate_limit = RateLimitedAnswers(settings.answer_rate, settings.answer_burst)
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
    app.add_middleware(BodySizeLimit)  # outermost but for ResponseHeaders: nothing reads a body before it
    app.add_exception_handler(RequestValidationError, _one_line_validation_error)
    app.add_exception_handler(StarletteHTTPException, _http_error)
    app.add_exception_handler(AppError, app_error_response)
    app.add_exception_handler(LoginRequired, _login_redirect)
    app.add_exception_handler(OperationalError, _database_busy)
    app.add_exception_handler(Exception, _internal_error)
    app.mount("/static", StaticFiles(directory=static_dir()), name="static")
    for router in ROUTERS:
        app.include_router(router)
    api_docs.install(app)  # /docs: Swagger UI from our own origin

    @app.get("/health", tags=["ops"], response_model=Health)
    async def health() -> dict[str, str]:
        # async: answered on the event loop, not queued behind training in the thread pool
        return {"status": "ok", "version": app.version}

    return app


def app_from_environment() -> FastAPI:
    """One server worker's app (``jpal serve --workers N`` has uvicorn call this in each worker
    process): settings from the ``JPAL_*`` environment, its own engine, agent cache and caches.
    The parent process has already migrated the database and made the cookie secret."""
    import os

    import torch

    from app import logs

    torch.set_num_threads(1)  # as `jpal serve`: one intra-op thread per training request
    logs.configure(
        os.environ.get("JPAL_LOG_LEVEL", "warning"), "json" if os.environ.get("JPAL_LOG_FORMAT") == "json" else "text"
    )
    return create_app(get_settings())
