"""Experimenter accounts: creation, roles, password resets, disabling and login checks.

Roles: ``admin`` (accounts and every study), ``experimenter`` (own studies and those shared with
them), ``viewer`` (read-only access to shared studies). The first account of a server, when no
role is asked for, is an admin. A password reset and disabling end the account's dashboard
logins at once (app.services.accounts.dashboard_sessions).

Only an argon2 hash of a password is stored (argon2-cffi's ``PasswordHasher`` with its default,
RFC 9106 low-memory parameters). A login attempt for an unknown name still verifies a hash, so
that the response time does not tell which names exist.
"""

from __future__ import annotations

import re
import secrets
from functools import cache

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from app.db import accounts as db_accounts
from app.db import dashboard_sessions
from app.db.models import Experimenter, utc_now
from app.errors import Invalid

DEMO_USERNAME = "demo"
ROLES = ("admin", "experimenter", "viewer")
MIN_PASSWORD_LENGTH = 8
MAX_PASSWORD_LENGTH = 1024
USERNAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.@-]{0,99}$")

_hasher = PasswordHasher()


@cache
def _dummy_hash() -> str:
    """What an unknown name's password is checked against. Made at a process's first login attempt
    whether its name exists or not, so that its time does not tell; not at import (one argon2 hash,
    ~0.2 s of every server start and CLI command that imports this module)."""
    return _hasher.hash(secrets.token_urlsafe(16))


class AccountError(Invalid):
    """An account that cannot be created as asked (bad name or password, duplicate name)."""


def check_username(username: str) -> str:
    """``username`` if it is a valid account name (1-100 letters, digits, ``_ . @ -``)."""
    if not USERNAME_PATTERN.fullmatch(username):
        raise AccountError(
            "a user name is 1 to 100 letters, digits, '_', '.', '@' or '-', starting with a letter or digit"
        )
    return username


def check_password(password: str) -> str:
    """``password`` if it is acceptable (8 to 1024 characters)."""
    if not MIN_PASSWORD_LENGTH <= len(password) <= MAX_PASSWORD_LENGTH:
        raise AccountError(f"a password has {MIN_PASSWORD_LENGTH} to {MAX_PASSWORD_LENGTH} characters")
    return password


def generate_password() -> str:
    """A fresh random password (about 96 bits, URL-safe characters)."""
    return secrets.token_urlsafe(12)


def check_role(role: str) -> str:
    if role not in ROLES:
        raise AccountError(f"a role is one of {', '.join(ROLES)}")
    return role


def create_user(factory: sessionmaker[Session], username: str, password: str, role: str | None = None) -> int:
    """Create an account; returns its id. Without ``role``: an admin if the server has no account
    yet, else an experimenter. A taken name raises ``AccountError``."""
    check_username(username)
    if role is not None:
        check_role(role)
    password_hash = _hasher.hash(check_password(password))
    try:
        with factory() as db, db.begin():
            if db_accounts.experimenter_by_username(db, username) is not None:
                raise AccountError(f"an experimenter named {username!r} already exists")
            chosen = role or ("experimenter" if db_accounts.has_accounts(db) else "admin")
            account = Experimenter(username=username, password_hash=password_hash, role=chosen)
            return db_accounts.add_experimenter(db, account).id
    except IntegrityError as error:  # created concurrently
        raise AccountError(f"an experimenter named {username!r} already exists") from error


def set_password(factory: sessionmaker[Session], username: str, password: str, role: str = "experimenter") -> int:
    """Create ``username`` (with ``role``) and ``password``, or reset the password of the existing
    account (its role stays; its logins end)."""
    check_username(username)
    password_hash = _hasher.hash(check_password(password))
    with factory() as db, db.begin():
        experimenter = db_accounts.experimenter_by_username(db, username)
        if experimenter is None:
            account = Experimenter(username=username, password_hash=password_hash, role=check_role(role))
            experimenter = db_accounts.add_experimenter(db, account)
        experimenter.password_hash = password_hash
        dashboard_sessions.delete_sessions_of(db, experimenter.id)
        return experimenter.id


def reset_password(factory: sessionmaker[Session], username: str, password: str) -> None:
    """Give an existing account a new password; every login it had ends."""
    check_username(username)
    password_hash = _hasher.hash(check_password(password))
    with factory() as db, db.begin():
        experimenter = _existing(db, username)
        experimenter.password_hash = password_hash
        dashboard_sessions.delete_sessions_of(db, experimenter.id)


def disable_user(factory: sessionmaker[Session], username: str, disabled: bool = True) -> None:
    """Disable the account (no login, every login it had ends), or enable it again."""
    with factory() as db, db.begin():
        experimenter = _existing(db, username)
        experimenter.disabled_at = (experimenter.disabled_at or utc_now()) if disabled else None
        if disabled:
            dashboard_sessions.delete_sessions_of(db, experimenter.id)


def list_users(factory: sessionmaker[Session]) -> list[Experimenter]:
    """Every account, by name."""
    with factory() as db:
        users = db_accounts.all_experimenters(db)
        db.expunge_all()
    return users


def _existing(db: Session, username: str) -> Experimenter:
    experimenter = db_accounts.experimenter_by_username(db, username)
    if experimenter is None:
        raise AccountError(f"no account named {username!r}")
    return experimenter


def reset_demo_experimenter(factory: sessionmaker[Session]) -> str:
    """Give the demo account (created if missing) a fresh random password and return it."""
    password = generate_password()
    set_password(factory, DEMO_USERNAME, password, role="admin")  # the demo server's first admin
    return password


def authenticate(factory: sessionmaker[Session], username: str, password: str) -> Experimenter | None:
    """The account if ``password`` is its password and it is not disabled (its last login is then
    recorded), else None."""
    if len(password) > MAX_PASSWORD_LENGTH or len(username) > 100:
        return None
    dummy_hash = _dummy_hash()
    with factory() as db, db.begin():
        experimenter = db_accounts.experimenter_by_username(db, username)
        if not _verify(experimenter.password_hash if experimenter else dummy_hash, password) or experimenter is None:
            return None
        if experimenter.disabled_at is not None:
            return None
        if _hasher.check_needs_rehash(experimenter.password_hash):
            experimenter.password_hash = _hasher.hash(password)
        experimenter.last_login_at = utc_now()
        db.flush()
        db.expunge(experimenter)
        return experimenter


def _verify(password_hash: str, password: str) -> bool:
    try:
        return _hasher.verify(password_hash, password)
    except (VerificationError, InvalidHashError):
        return False
