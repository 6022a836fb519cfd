"""``jpal serve``: the web app under uvicorn, one process or several behind one port."""

from __future__ import annotations

import os
import tempfile
from enum import StrEnum
from typing import TYPE_CHECKING, Annotated, Any

import typer

from app.cli.database import migrated_manager, safe_url

if TYPE_CHECKING:
    from app.config import Settings
    from app.services.participant import SessionManager

MAX_SERVE_WORKERS = 16  # each worker holds its own torch and agent cache (a few hundred MB)
# On SIGTERM uvicorn stops accepting and waits for the requests in flight; an open monitor stream
# (SSE) never ends by itself, so after this long the remaining ones are cancelled. An answer whose
# training is still running then is not committed (its client sees the connection close, not an ack).
GRACEFUL_SHUTDOWN_SECONDS = 3


class LogLevel(StrEnum):
    debug = "debug"
    info = "info"
    warning = "warning"
    error = "error"


class LogFormatChoice(StrEnum):
    text = "text"
    json = "json"


def serve(
    host: Annotated[str, typer.Option(help="Address to listen on.")] = "127.0.0.1",
    port: Annotated[int, typer.Option(min=1, max=65535, help="Port to listen on.")] = 8000,
    demo: Annotated[bool, typer.Option(help="Create a demo session of each algorithm and print the links.")] = False,
    workers: Annotated[
        int,
        typer.Option(
            min=1,
            max=MAX_SERVE_WORKERS,
            help="Server processes behind the one port (uvicorn workers); PostgreSQL is recommended for more than 1.",
        ),
    ] = 1,
    forwarded_allow_ips: Annotated[
        str,
        typer.Option(
            help="Comma-separated addresses of reverse proxies whose X-Forwarded-For/-Proto to trust "
            "(default: none, not even loopback; '*' trusts every client, only behind a proxy that "
            "sets the header itself)."
        ),
    ] = "",
    log_level: Annotated[
        LogLevel, typer.Option(case_sensitive=False, help="Least severe log line written (info: one per request).")
    ] = LogLevel.warning,
    log_format: Annotated[
        LogFormatChoice, typer.Option(case_sensitive=False, help="text, or json: one JSON object per line.")
    ] = LogFormatChoice.text,
) -> None:
    """Migrate the database to the newest schema and serve the web app (uvicorn)."""
    import torch
    import uvicorn

    from app import logs
    from app.config import get_settings
    from app.web.app import create_app

    logs.configure(log_level.value, log_format.value)
    os.environ["JPAL_LOG_LEVEL"], os.environ["JPAL_LOG_FORMAT"] = log_level.value, log_format.value  # for workers

    # One intra-op thread per training request, as in the simulations: many participants train
    # at once in the thread pool, and results must not depend on the thread count.
    torch.set_num_threads(1)

    settings = get_settings()
    manager = migrated_manager(settings)
    base_url = settings.base_url if "base_url" in settings.model_fields_set else f"http://{host}:{port}"
    # Links point at the configured address, else at the one we serve on: never at a Host header.
    settings = settings.model_copy(update={"base_url": base_url})
    os.environ["JPAL_BASE_URL"] = base_url  # for the worker processes' own settings
    proxy = proxy_options(forwarded_allow_ips)
    if demo:
        from app.services.accounts import DEMO_USERNAME, reset_demo_experimenter
        from app.services.studies import DEMO_STUDY, demo_links

        typer.echo(f"Demo participant links (study {DEMO_STUDY!r}):")
        for new_link in demo_links(manager.session_factory, base_url):
            typer.echo(f"  {new_link.algorithm:10} {new_link.url}")
        from app.services.study_entry import entry_link_of

        entry_link = entry_link_of(manager.session_factory, DEMO_STUDY, base_url)
        typer.echo(f"Demo entry link (one URL for every participant): {entry_link}")

        password = reset_demo_experimenter(manager.session_factory)
        typer.echo(f"Dashboard: {base_url.rstrip('/')}/dashboard  user {DEMO_USERNAME}  password {password}")
    _compile_session_numerics()
    processes = f", {workers} worker processes" if workers > 1 else ""
    typer.echo(f"Serving on http://{host}:{port} (database: {safe_url(settings.sqlalchemy_url())}{processes})")
    if workers == 1:
        uvicorn.run(create_app(settings, manager), host=host, port=port, **_uvicorn_options(proxy))
        return
    _serve_workers(settings, manager, host, port, workers, proxy)


def _compile_session_numerics() -> None:
    """Compile (or load from the on-disk cache) the training epoch before the first participant
    answers, when new sessions train with the compiled numerics; the worker processes of
    --workers N then load the cached code instead of compiling it."""
    from app.core.numerics import NUMERICS
    from app.services.participant.creation import SESSION_NUMERICS

    if NUMERICS[SESSION_NUMERICS].compiled_epoch:
        from app.core.compiled_network import warm_up

        typer.echo(f"Compiled the training epoch ({SESSION_NUMERICS} numerics) in {warm_up():.1f} s")


def proxy_options(forwarded_allow_ips: str) -> list[str]:
    """uvicorn's proxy settings: forwarded headers only from the named proxies (uvicorn's own
    default trusts 127.0.0.1, so any local proxy that passes a client's header on would let each
    request claim a new address)."""
    return [part.strip() for part in forwarded_allow_ips.split(",") if part.strip()]


def _uvicorn_options(proxy: list[str]) -> dict[str, Any]:
    """What one process and several share: our own logging (app.logs, app.web.access_log), the
    bounded graceful shutdown, and forwarded headers only from the named proxies."""
    return {
        "log_config": None,
        "access_log": False,
        "timeout_graceful_shutdown": GRACEFUL_SHUTDOWN_SECONDS,
        "proxy_headers": bool(proxy),
        "forwarded_allow_ips": proxy,
    }


def _serve_workers(
    settings: Settings, manager: SessionManager, host: str, port: int, workers: int, proxy: list[str]
) -> None:
    """uvicorn's supervisor: ``workers`` processes share the socket, each builds its app from the
    environment (``app_from_environment``); this process only migrates (done) and supervises."""
    import uvicorn

    settings.cookie_secret()  # made once here: the workers would race to create different ones
    engine = manager.session_factory.kw.get("bind")
    if engine is not None:
        engine.dispose()  # the workers open their own connections
    with tempfile.TemporaryDirectory(prefix="jpal-metrics-") as metrics_dir:
        os.environ["PROMETHEUS_MULTIPROC_DIR"] = metrics_dir  # each worker's metrics, summed by /metrics
        uvicorn.run(
            "app.web.app:app_from_environment",
            factory=True,
            workers=workers,
            host=host,
            port=port,
            **_uvicorn_options(proxy),
        )
