"""``jpal config``: the settings a server started here would use, and the risky ones."""

from __future__ import annotations

from typing import Annotated

import typer


def config_command(
    host: Annotated[
        str, typer.Option(help="The address `jpal serve` will listen on (for its warnings).")
    ] = "127.0.0.1",
    strict: Annotated[
        bool, typer.Option(help="Exit with status 1 if there is a warning (for a deploy script).")
    ] = False,
) -> None:
    """Print the effective JPAL_ settings (secrets hidden) and warn about the risky ones."""
    from app.config import config_warnings, effective_settings, get_settings

    settings = get_settings()
    shown = effective_settings(settings)
    width = max(len(line.variable) for line in shown)
    for line in shown:
        typer.echo(f"{line.variable:<{width}}  {line.value}  [{line.source}]")
    warnings = config_warnings(settings, host)
    for warning in warnings:
        typer.echo(f"warning: {warning}", err=True)
    if strict and warnings:
        raise typer.Exit(1)
