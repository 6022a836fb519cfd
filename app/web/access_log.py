"""One access-log line per request (logger ``jpal.access``) and the HTTP metrics.

A pure ASGI middleware, outermost, so that it also sees what the inner ones refuse (413) and
streams (the monitor's SSE: logged when the stream ends). The path logged is the route's template
(``/s/{token}``), never the requested path: participant links carry their token in it. Each
response gets an ``X-Request-ID``: the client's (a proxy's) if it is well formed (1 to 64 letters,
digits, ``-``, ``_``, ``.``: nothing that could forge a log line or carry much), else one made here.
"""

from __future__ import annotations

import logging
import re
import secrets
import time
from collections.abc import Sequence

from prometheus_client import Counter, Histogram
from starlette.datastructures import MutableHeaders
from starlette.routing import BaseRoute, Mount
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app import logs

access = logging.getLogger("jpal.access")
REQUEST_ID_HEADER = "X-Request-ID"
ANSWER_ROUTE = ("POST", "/api/sessions/{token}/answers")
UNMATCHED = "<unmatched>"
WELL_FORMED_REQUEST_ID = re.compile(r"[A-Za-z0-9._-]{1,64}")

RESPONSES = Counter("jpal_http_responses", "HTTP responses by route template and status class.", ["route", "status"])
ANSWER_LATENCY = Histogram(
    "jpal_answer_latency_seconds",
    "Time to answer POST /api/sessions/{token}/answers (training and commit included).",
    buckets=(0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0, 30.0),
)


def request_id_of(scope: Scope) -> str:
    """The client's X-Request-ID if well formed, else a new random one."""
    for name, value in scope.get("headers", ()):
        if name == b"x-request-id":
            sent = value.decode("latin-1")
            if WELL_FORMED_REQUEST_ID.fullmatch(sent):
                return sent
            break
    return secrets.token_hex(8)


def route_template(scope: Scope, routes: Sequence[BaseRoute]) -> str:
    route = scope.get("route")
    path = getattr(route, "path", None)
    if isinstance(path, str):
        return path
    for candidate in routes:  # a mount (/static) puts no route in the scope
        if isinstance(candidate, Mount) and scope["path"].startswith(candidate.path + "/"):
            return candidate.path + "/{path}"
    return UNMATCHED


class AccessLog:
    def __init__(self, app: ASGIApp, worker: str, routes: Sequence[BaseRoute]) -> None:
        self.app = app
        self.worker = worker
        self.routes = routes  # the app's own list: routes added later are seen too

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        request_id = request_id_of(scope)
        logs.WORKER.set(self.worker)
        context = logs.REQUEST_ID.set(request_id)  # on every record written while it is handled
        status = 500  # if the app fails before it answers, the server answers 500

        async def send_with_id(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
                MutableHeaders(scope=message)[REQUEST_ID_HEADER] = request_id
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        finally:
            self._record(scope, status, time.perf_counter() - started, request_id)
            logs.REQUEST_ID.reset(context)

    def _record(self, scope: Scope, status: int, seconds: float, request_id: str) -> None:
        method, route = str(scope["method"]), route_template(scope, self.routes)
        RESPONSES.labels(route, f"{status // 100}xx").inc()
        if (method, route) == ANSWER_ROUTE:
            ANSWER_LATENCY.observe(seconds)
        access.info(
            "%s %s %d %.1fms",
            method,
            route,
            status,
            seconds * 1000,
            extra={
                "request_id": request_id,
                "worker": self.worker,
                "method": method,
                "route": route,
                "status": status,
                "latency_ms": round(seconds * 1000, 2),
            },
        )
