"""``/metrics`` in the Prometheus text format: the counters and histograms of
app.services.operations.telemetry and app.web.access_log (summed over the server's worker processes when
``PROMETHEUS_MULTIPROC_DIR`` is set), and the running participant sessions, counted in the
database at each scrape.

Closed to anonymous clients: a logged-in experimenter, or ``Authorization: Bearer
$JPAL_METRICS_TOKEN`` (for a scraper), may read it; ``JPAL_METRICS_PUBLIC=true`` opens it.
"""

from __future__ import annotations

import os
import secrets

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import Response
from prometheus_client import CONTENT_TYPE_LATEST, REGISTRY, CollectorRegistry, Gauge, generate_latest
from prometheus_client.multiprocess import MultiProcessCollector

from app.db.activity import running_sessions
from app.web.auth import LoginRequired
from app.web.deps import require_experimenter, session_factory

router = APIRouter()


def _allowed(request: Request) -> bool:
    settings = request.app.state.settings
    if settings.metrics_public:
        return True
    scheme, _, credentials = request.headers.get("authorization", "").partition(" ")
    if settings.metrics_token and scheme.lower() == "bearer":
        return secrets.compare_digest(credentials.encode(), settings.metrics_token.encode())
    try:
        require_experimenter(request)
    except (LoginRequired, HTTPException):
        return False
    return True


def _process_metrics() -> bytes:
    if "PROMETHEUS_MULTIPROC_DIR" in os.environ:
        registry = CollectorRegistry()
        MultiProcessCollector(registry)
        return generate_latest(registry)
    return generate_latest(REGISTRY)


def _database_metrics(request: Request) -> bytes:
    registry = CollectorRegistry()
    active = Gauge("jpal_active_sessions", "Participant sessions running (answered, not closed).", registry=registry)
    with session_factory(request)() as db:
        active.set(running_sessions(db))
    return generate_latest(registry)


@router.get("/metrics", include_in_schema=False)
def metrics(request: Request) -> Response:
    if not _allowed(request):
        raise HTTPException(status_code=401, detail="metrics: log in, or send the metrics token")
    return Response(_process_metrics() + _database_metrics(request), media_type=CONTENT_TYPE_LATEST)
