"""The rate of failed dashboard logins: at most ``max_failures`` per key (account name, client
address) within ``window_seconds``, a sliding window, counted in the database so that the limit
holds across all server processes (``jpal serve --workers N``) and restarts.

An attempt is counted as a failure *before* its password is checked, in one serialized
transaction with the check of the count, and uncounted again if the password was right. So
concurrent attempts, on any worker, can never get more than ``max_failures`` password checks
past the limit.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta

from sqlalchemy.orm import Session, sessionmaker

from app.db import logins
from app.db.models import utc_now

MAX_LOGIN_FAILURES = 5
LOGIN_WINDOW_SECONDS = 60.0


@dataclass(frozen=True)
class LoginAttempt:
    """Either refused (``retry_after`` whole seconds) or counted as a failure until it succeeds."""

    retry_after: int | None = None
    counted: list[int] = field(default_factory=list)


def key_hash(key: str) -> str:
    """The stored form of a key: a password typed into the name field must not be kept."""
    return hashlib.sha256(key.encode("utf-8")).hexdigest()


def _aware(moment: datetime) -> datetime:
    """SQLite gives back naive datetimes; they are UTC."""
    return moment if moment.tzinfo is not None else moment.replace(tzinfo=UTC)


class LoginRateLimiter:
    """Counts failed logins in the database; ``clock`` (aware UTC datetimes) is injectable."""

    def __init__(
        self,
        factory: sessionmaker[Session],
        max_failures: int = MAX_LOGIN_FAILURES,
        window_seconds: float = LOGIN_WINDOW_SECONDS,
        clock: Callable[[], datetime] = utc_now,
    ) -> None:
        self._factory = factory
        self.max_failures = max_failures
        self.window = timedelta(seconds=window_seconds)
        self.clock = clock

    def start(self, keys: Iterable[str]) -> LoginAttempt:
        """Refuse the attempt if any key is at its limit, else count it as a failure of every key."""
        hashes = sorted({key_hash(key) for key in keys})
        now = self.clock()
        with self._factory() as db, db.begin():
            logins.lock_login_bookkeeping(db)
            logins.prune_failures(db, now - self.window)
            waits = []
            for hashed in hashes:
                times = logins.newest_failures(db, hashed, now - self.window, self.max_failures)
                if len(times) >= self.max_failures:
                    waits.append((_aware(times[-1]) + self.window - now).total_seconds())
            if waits:
                return LoginAttempt(retry_after=max(1, math.ceil(max(waits))))
            return LoginAttempt(counted=logins.add_failures(db, hashes, now))

    def succeeded(self, attempt: LoginAttempt) -> None:
        """The password was right: the attempt does not count."""
        if attempt.counted:
            with self._factory() as db, db.begin():
                logins.delete_failures(db, attempt.counted)
