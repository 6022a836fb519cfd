"""Experimenter accounts: creation, password resets and login checks.

Only an argon2 hash of a password is stored (argon2-cffi's ``PasswordHasher`` with its default,
RFC 9106 low-memory parameters). A login attempt for an unknown name still verifies a hash, so
that the response time does not tell which names exist.
"""

from __future__ import annotations

import re
import secrets

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session, sessionmaker

from app.db import accounts as queries
from app.db.models import Experimenter, utc_now
from app.errors import Invalid

DEMO_USERNAME = "demo"
MIN_PASSWORD_LENGTH = 8
MAX_PASSWORD_LENGTH = 1024
USERNAME_PATTERN = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.@-]{0,99}$")

_hasher = PasswordHasher()
_DUMMY_HASH = _hasher.hash(secrets.token_urlsafe(16))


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


def create_user(factory: sessionmaker[Session], username: str, password: str) -> int:
    """Create an experimenter account; returns its id. A taken name raises ``AccountError``."""
    check_username(username)
    password_hash = _hasher.hash(check_password(password))
    try:
        with factory() as db, db.begin():
            if queries.experimenter_by_username(db, username) is not None:
                raise AccountError(f"an experimenter named {username!r} already exists")
            return queries.add_experimenter(db, Experimenter(username=username, password_hash=password_hash)).id
    except IntegrityError as error:  # created concurrently
        raise AccountError(f"an experimenter named {username!r} already exists") from error


def set_password(factory: sessionmaker[Session], username: str, password: str) -> int:
    """Create ``username`` with ``password``, or reset the password of the existing account."""
    check_username(username)
    password_hash = _hasher.hash(check_password(password))
    with factory() as db, db.begin():
        experimenter = queries.experimenter_by_username(db, username)
        if experimenter is None:
            experimenter = queries.add_experimenter(db, Experimenter(username=username, password_hash=password_hash))
        experimenter.password_hash = password_hash
        return experimenter.id


def reset_demo_experimenter(factory: sessionmaker[Session]) -> str:
    """Give the demo account (created if missing) a fresh random password and return it."""
    password = generate_password()
    set_password(factory, DEMO_USERNAME, password)
    return password


def authenticate(factory: sessionmaker[Session], username: str, password: str) -> Experimenter | None:
    """The account if ``password`` is its password (its last login is then recorded), else None."""
    if len(password) > MAX_PASSWORD_LENGTH or len(username) > 100:
        return None
    with factory() as db, db.begin():
        experimenter = queries.experimenter_by_username(db, username)
        if not _verify(experimenter.password_hash if experimenter else _DUMMY_HASH, password) or experimenter is None:
            return None
        if _hasher.check_needs_rehash(experimenter.password_hash):
            experimenter.password_hash = _hasher.hash(password)
        experimenter.last_login_at = utc_now()
        db.flush()
        db.expunge(experimenter)
        return experimenter


def experimenter_by_id(factory: sessionmaker[Session], experimenter_id: int) -> Experimenter | None:
    """The account (detached) a logged-in browser session names, if it still exists."""
    with factory() as db:
        experimenter = queries.experimenter_by_id(db, experimenter_id)
        if experimenter is not None:
            db.expunge(experimenter)
        return experimenter


def _verify(password_hash: str, password: str) -> bool:
    try:
        return _hasher.verify(password_hash, password)
    except (VerificationError, InvalidHashError):
        return False
