"""The ``jpal`` command: parses flags and calls the services (one module per group of commands)."""

from __future__ import annotations

import sys
from typing import Annotated

import typer
from typer.exceptions import Abort, TyperException

from app.cli import (
    admin,
    analysis,
    configuration,
    participants,
    planning,
    robot,
    seeds,
    serving,
    simulations,
    studies,
)
from app.cli.database import database_error

app = typer.Typer(
    help="JPAL-HA Lab: train a safe gridworld agent from human (or simulated) answers.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _print_version(wanted: bool) -> None:
    if wanted:
        from app.resources import version

        typer.echo(f"jpal {version()}")
        raise typer.Exit()


@app.callback()
def _root(
    _version: Annotated[
        bool,
        typer.Option("--version", callback=_print_version, is_eager=True, help="Print the version and exit."),
    ] = False,
) -> None:
    """JPAL-HA Lab command line."""


app.command()(simulations.simulate)
app.command()(simulations.sweep)
app.command("fit-human")(planning.fit_human)
app.command()(planning.plan)
app.command()(analysis.analyse)
app.command()(seeds.seeds)
app.command()(serving.serve)
app.command("config")(configuration.config_command)
app.command()(participants.link)
app.command()(participants.bot)
app.command("robot")(robot.robot_command)
app.command("export")(participants.export_csv)
app.command("replay")(participants.replay_session)
app.add_typer(admin.admin_app, name="admin")
app.add_typer(studies.study_app, name="study")


def main() -> None:
    """Entry point: usage errors come out as one line, without a traceback."""
    try:
        code = app(standalone_mode=False)
    except TyperException as error:
        typer.echo(f"jpal: error: {' '.join(error.format_message().split())}", err=True)
        sys.exit(error.exit_code)
    except Abort:
        typer.echo("jpal: aborted", err=True)
        sys.exit(130)
    except (ValueError, OSError) as error:
        typer.echo(f"jpal: error: {error}", err=True)
        sys.exit(1)
    except Exception as error:
        message = database_error(error)
        if message is None:
            raise
        typer.echo(f"jpal: error: {message}", err=True)
        sys.exit(1)
    sys.exit(code if isinstance(code, int) else 0)
