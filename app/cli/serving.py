"""``jpal serve``: the web app under uvicorn, one process or several behind one port."""

from __future__ import annotations

import logging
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
# On SIGTERM uvicorn stops accepting and waits for the requests in flight, then cancels the rest.
# A cancelled answer may still be committed by its thread while its client gets a 500; the grace
# covers the slowest answer on a busy machine (training takes seconds there). Open monitor streams
# end at once (app.web.draining), so an idle server still stops within a second or two.
GRACEFUL_SHUTDOWN_SECONDS = 30
MAX_GRACEFUL_SHUTDOWN_SECONDS = 3600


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
    graceful_shutdown_s: Annotated[
        int,
        typer.Option(
            "--graceful-shutdown-s",
            min=1,
            max=MAX_GRACEFUL_SHUTDOWN_SECONDS,
            help="On SIGTERM, seconds the requests in flight (answers being trained) get to finish.",
        ),
    ] = GRACEFUL_SHUTDOWN_SECONDS,
) -> None:
    """Migrate the database to the newest schema and serve the web app (uvicorn)."""
    import torch
    import uvicorn

    from app import logs
    from app.config import config_warnings, get_settings
    from app.web.app import create_app

    logs.configure(log_level.value, log_format.value)
    os.environ["JPAL_LOG_LEVEL"], os.environ["JPAL_LOG_FORMAT"] = log_level.value, log_format.value  # for workers

    # One intra-op thread per training request, as in the simulations: many participants train
    # at once in the thread pool, and results must not depend on the thread count.
    torch.set_num_threads(1)

    settings = get_settings()
    risky = config_warnings(settings, host)  # before base_url is filled in below: an unset one is a risk
    manager = migrated_manager(settings)
    base_url = settings.base_url if "base_url" in settings.model_fields_set else f"http://{host}:{port}"
    # Links point at the configured address, else at the one we serve on: never at a Host header.
    settings = settings.model_copy(update={"base_url": base_url})
    os.environ["JPAL_BASE_URL"] = base_url  # for the worker processes' own settings
    options = _uvicorn_options(proxy_options(forwarded_allow_ips), graceful_shutdown_s)
    if demo:
        _print_demo(manager, base_url)
    for warning in risky:
        logging.getLogger("jpal.serve").warning("%s", warning, extra={"event": "risky_setting"})
    _compile_session_numerics()
    processes = f", {workers} worker processes" if workers > 1 else ""
    database = safe_url(settings.sqlalchemy_url())
    logs.announce(
        f"Serving on http://{host}:{port} (database: {database}{processes})",
        log_format.value,
        event="serving",
        address=f"http://{host}:{port}",
        database=database,
        workers=workers,
    )
    logs.announce(
        f"Front page: {base_url.rstrip('/')}/ (login, API docs, health check)",
        log_format.value,
        event="front_page",
        url=f"{base_url.rstrip('/')}/",
    )
    if workers == 1:
        uvicorn.run(create_app(settings, manager), host=host, port=port, **options)
        return
    _serve_workers(settings, manager, host, port, workers, options)


def _print_demo(manager: SessionManager, base_url: str) -> None:
    """The demo's participant links and dashboard password, on the terminal (stdout) only: they
    are secrets, so they are never log records (a collector keeps those), in any format."""
    from app.services.accounts import DEMO_USERNAME, reset_demo_experimenter
    from app.services.studies import DEMO_STUDY, demo_links, entry_link_of

    typer.echo(f"Demo participant links (study {DEMO_STUDY!r}):")
    for new_link in demo_links(manager.session_factory, base_url):
        typer.echo(f"  {new_link.algorithm:10} {new_link.url}")
    entry_link = entry_link_of(manager.session_factory, DEMO_STUDY, base_url)
    typer.echo(f"Demo entry link (one URL for every participant): {entry_link}")
    password = reset_demo_experimenter(manager.session_factory)
    typer.echo(f"Dashboard: {base_url.rstrip('/')}/dashboard  user {DEMO_USERNAME}  password {password}")


def _compile_session_numerics() -> None:
    """Compile (or load from the on-disk cache) the training epoch before the first participant
    answers, when new sessions train with the compiled numerics; the worker processes of
    --workers N then load the cached code instead of compiling it."""
    from app.core.numerics import NUMERICS
    from app.services.participant import SESSION_NUMERICS

    if NUMERICS[SESSION_NUMERICS].compiled_epoch:
        from app.core.compiled_network import warm_up

        typer.echo(f"Compiled the training epoch ({SESSION_NUMERICS} numerics) in {warm_up():.1f} s")


def proxy_options(forwarded_allow_ips: str) -> list[str]:
    """uvicorn's proxy settings: forwarded headers only from the named proxies (uvicorn's own
    default trusts 127.0.0.1, so any local proxy that passes a client's header on would let each
    request claim a new address)."""
    return [part.strip() for part in forwarded_allow_ips.split(",") if part.strip()]


def _uvicorn_options(proxy: list[str], graceful_shutdown_s: int = GRACEFUL_SHUTDOWN_SECONDS) -> dict[str, Any]:
    """What one process and several share: our own logging (app.logs, app.web.access_log), the
    bounded graceful shutdown, and forwarded headers only from the named proxies."""
    return {
        "log_config": None,
        "access_log": False,
        "timeout_graceful_shutdown": graceful_shutdown_s,
        "proxy_headers": bool(proxy),
        "forwarded_allow_ips": proxy,
    }


def _serve_workers(
    settings: Settings, manager: SessionManager, host: str, port: int, workers: int, options: dict[str, Any]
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
            **options,
        )
