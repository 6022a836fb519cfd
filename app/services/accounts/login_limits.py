"""The rate of failed dashboard logins, counted in the database so that the limits hold across
all server processes (``jpal serve --workers N``) and restarts.

Two limits, so that an attacker is slowed down without locking the real user out:

- per (account name, client address) pair: at most ``max_failures`` within ``window_seconds``
  (a sliding window), then a short back-off (refused with ``retry_after``, no password check);
- per account name, from anywhere: past ``name_ceiling`` failures within ``name_window_seconds``
  every further attempt is *delayed* (``delay`` seconds, doubling every ``doubling`` failures, at
  most ``max_delay``) but still checked, so the right password from a new address still logs in.
  Each time the count reaches a multiple of the ceiling, a warning is logged: the account is
  under attack.

An attempt is counted as a failure *before* its password is checked, in one serialized
transaction with the check of the count, and uncounted again if the password was right. So
concurrent attempts, on any worker, can never get more than ``max_failures`` password checks
past a pair's limit.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
import math
from collections.abc import Awaitable, Callable, Iterable
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta

from sqlalchemy.orm import Session, sessionmaker

from app.db import logins
from app.db.models import utc_now

logger = logging.getLogger(__name__)

MAX_LOGIN_FAILURES = 5
LOGIN_WINDOW_SECONDS = 60.0
NAME_CEILING = 20
NAME_WINDOW_SECONDS = 15 * 60.0
BASE_DELAY_SECONDS = 0.25
MAX_DELAY_SECONDS = 8.0
DOUBLING = 5  # failures past the ceiling per doubling of the delay


@dataclass(frozen=True)
class LoginAttempt:
    """Either refused (``retry_after`` whole seconds) or counted as a failure until it succeeds,
    after waiting ``delay`` seconds (an account under attack)."""

    retry_after: int | None = None
    counted: list[int] = field(default_factory=list)
    delay: float = 0.0


def key_hash(key: str) -> str:
    """The stored form of a key: a password typed into the name field must not be kept."""
    return hashlib.sha256(key.encode("utf-8")).hexdigest()


def _aware(moment: datetime) -> datetime:
    """SQLite gives back naive datetimes; they are UTC."""
    return moment if moment.tzinfo is not None else moment.replace(tzinfo=UTC)


class LoginRateLimiter:
    """Counts failed logins in the database; ``clock`` (aware UTC datetimes) and ``sleep`` (awaited
    for a delay: the wait holds no thread) are injectable."""

    def __init__(
        self,
        factory: sessionmaker[Session],
        max_failures: int = MAX_LOGIN_FAILURES,
        window_seconds: float = LOGIN_WINDOW_SECONDS,
        clock: Callable[[], datetime] = utc_now,
        sleep: Callable[[float], Awaitable[None]] = asyncio.sleep,
        name_ceiling: int = NAME_CEILING,
        name_window_seconds: float = NAME_WINDOW_SECONDS,
        max_delay: float = MAX_DELAY_SECONDS,
    ) -> None:
        self._factory = factory
        self.max_failures = max_failures
        self.window = timedelta(seconds=window_seconds)
        self.clock = clock
        self.sleep = sleep
        self.name_ceiling = name_ceiling
        self.name_window = timedelta(seconds=name_window_seconds)
        self.max_delay = max_delay

    def start(self, keys: Iterable[str], slowed: str | None = None) -> LoginAttempt:
        """Refuse the attempt if any of ``keys`` is at its limit, else count it as a failure of
        every key. The ``slowed`` key (the account name) is counted on every attempt, refused
        or not, and never refuses: past its ceiling it asks for a delay."""
        hashes = sorted({key_hash(key) for key in keys})
        now = self.clock()
        with self._factory() as db, db.begin():
            logins.lock_login_bookkeeping(db)
            logins.prune_failures(db, now - max(self.window, self.name_window))
            delay, name_rows = 0.0, []
            if slowed is not None:
                name_rows = logins.add_failures(db, [key_hash(slowed)], now)
                delay = self._delay(slowed, logins.count_failures(db, key_hash(slowed), now - self.name_window))
            waits = []
            for hashed in hashes:
                times = logins.newest_failures(db, hashed, now - self.window, self.max_failures)
                if len(times) >= self.max_failures:
                    waits.append((_aware(times[-1]) + self.window - now).total_seconds())
            if waits:
                return LoginAttempt(retry_after=max(1, math.ceil(max(waits))))
            return LoginAttempt(counted=logins.add_failures(db, hashes, now) + name_rows, delay=delay)

    def _delay(self, key: str, name_failures: int) -> float:
        """The wait before checking a password of an account with this many recent failures."""
        if name_failures >= self.name_ceiling and name_failures % self.name_ceiling == 0:
            logger.warning(
                "login: account %r is under attack: %d failed logins for its name within %d s",
                key.removeprefix("user:")[:100],
                name_failures,
                int(self.name_window.total_seconds()),
            )
        excess = name_failures - self.name_ceiling
        if excess <= 0:
            return 0.0
        return float(min(self.max_delay, BASE_DELAY_SECONDS * 2 ** ((excess - 1) / DOUBLING)))

    def succeeded(self, attempt: LoginAttempt) -> None:
        """The password was right: the attempt does not count."""
        if attempt.counted:
            with self._factory() as db, db.begin():
                logins.delete_failures(db, attempt.counted)
