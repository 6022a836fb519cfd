"""``jpal admin``: dashboard accounts, their logins and study shares."""

from __future__ import annotations

import sys
from enum import StrEnum
from typing import Annotated

import typer

from app.cli.database import migrated_session_factory
from app.db import MAX_ROW_ID

admin_app = typer.Typer(help="Dashboard accounts, their logins and study shares.", no_args_is_help=True)


class Role(StrEnum):
    admin = "admin"
    experimenter = "experimenter"
    viewer = "viewer"


UserName = Annotated[str, typer.Argument(help="User name (letters, digits, _ . @ -).")]
PasswordStdin = Annotated[bool, typer.Option("--password-stdin", help="Read the password from stdin.")]


def _read_password(password_stdin: bool) -> str:
    """The password from stdin (one line), else asked twice (hidden)."""
    if password_stdin or not sys.stdin.isatty():
        return sys.stdin.readline().rstrip("\r\n")
    password: str = typer.prompt("Password", hide_input=True, confirmation_prompt=True)
    return password


@admin_app.command("create-user")
def admin_create_user(
    name: UserName,
    password_stdin: PasswordStdin = False,
    role: Annotated[
        Role | None, typer.Option(case_sensitive=False, help="Default: admin for the first account, else experimenter.")
    ] = None,
) -> None:
    """Create a dashboard account; the password is asked twice (hidden), or read from stdin."""
    from app.services.accounts import check_password, check_username, create_user, list_users

    check_username(name)
    password = check_password(_read_password(password_stdin))
    factory = migrated_session_factory()
    create_user(factory, name, password, role.value if role else None)
    created = next(user for user in list_users(factory) if user.username == name)
    typer.echo(f"created {created.role} {name!r}")


@admin_app.command("list-users")
def admin_list_users() -> None:
    """One line per account: name, role, disabled or active, last login."""
    from app.services.accounts import list_users

    for user in list_users(migrated_session_factory()):
        state = "disabled" if user.disabled_at else "active"
        last = user.last_login_at.isoformat(timespec="seconds") if user.last_login_at else "never"
        typer.echo(f"{user.username}\t{user.role}\t{state}\tlast login {last}")


@admin_app.command("disable-user")
def admin_disable_user(
    name: UserName, enable: Annotated[bool, typer.Option("--enable", help="Enable it again instead.")] = False
) -> None:
    """Disable an account: it cannot log in, and its dashboard logins end at once."""
    from app.services.accounts import disable_user

    disable_user(migrated_session_factory(), name, disabled=not enable)
    typer.echo(f"{'enabled' if enable else 'disabled'} {name!r}")


@admin_app.command("reset-password")
def admin_reset_password(name: UserName, password_stdin: PasswordStdin = False) -> None:
    """Set a new password (asked twice, or read from stdin); the account's logins end."""
    from app.services.accounts import check_password, reset_password

    reset_password(migrated_session_factory(), name, check_password(_read_password(password_stdin)))
    typer.echo(f"new password set for {name!r}; its logins were ended")


@admin_app.command("sessions")
def admin_sessions(
    name: UserName, revoke: Annotated[bool, typer.Option("--revoke", help="End every login of the account.")] = False
) -> None:
    """List the account's live dashboard logins, or end them all (--revoke)."""
    from app.services import accounts

    factory = migrated_session_factory()
    try:
        if revoke:
            typer.echo(f"ended {accounts.revoke_dashboard_sessions(factory, name)} logins of {name!r}")
            return
        for created, seen in accounts.active_dashboard_sessions(factory, name):
            typer.echo(
                f"logged in {created.isoformat(timespec='seconds')}\tlast used {seen.isoformat(timespec='seconds')}"
            )
    except LookupError as error:
        raise ValueError(str(error)) from error


@admin_app.command("share-study")
def admin_share_study(
    study: Annotated[int, typer.Argument(min=1, max=MAX_ROW_ID, help="Study id.")],
    name: UserName,
    remove: Annotated[bool, typer.Option("--remove", help="Stop sharing it.")] = False,
) -> None:
    """Share a study with an account (what it may do follows its role), or stop (--remove)."""
    from app.services.accounts import AccessError, share

    try:
        share(migrated_session_factory(), study, name, shared=not remove)
    except AccessError as error:
        raise ValueError(str(error)) from error
    typer.echo(f"study {study} {'no longer shared' if remove else 'shared'} with {name!r}")
