"""``jpal admin``: experimenter accounts."""

from __future__ import annotations

import sys
from typing import Annotated

import typer

from app.cli.database import migrated_manager
from app.config import get_settings

admin_app = typer.Typer(help="Experimenter accounts.", no_args_is_help=True)


@admin_app.command("create-user")
def admin_create_user(
    name: Annotated[str, typer.Argument(help="User name (letters, digits, _ . @ -).")],
    password_stdin: Annotated[bool, typer.Option("--password-stdin", help="Read the password from stdin.")] = False,
) -> None:
    """Create a dashboard account; the password is asked twice (hidden), or read from stdin."""
    from app.services.accounts import check_password, check_username, create_user

    check_username(name)
    if password_stdin or not sys.stdin.isatty():
        password = sys.stdin.readline().rstrip("\r\n")
    else:
        password = typer.prompt("Password", hide_input=True, confirmation_prompt=True)
    create_user(migrated_manager(get_settings()).session_factory, name, check_password(password))
    typer.echo(f"created experimenter {name!r}")
