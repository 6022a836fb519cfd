"""How fast one participant session may answer: a token bucket per session, in this server
process. A person needs well over a second per question; a client posting answers many times a
second is a script, and each answer (even a refused one) costs a transaction. Past the bucket's
``burst`` an answer waits for ``1 / per_second`` s to pass; earlier ones are refused with
``TooManyAnswers`` (429 with Retry-After) and change nothing. With ``jpal serve --workers N`` each
process keeps its own buckets, so the rate is at most N times the configured one.
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable

from app.errors import TooSoon

DEFAULT_ANSWERS_PER_SECOND = 20.0
DEFAULT_ANSWER_BURST = 40
MAX_TRACKED_SESSIONS = 10_000  # the least recently seen buckets beyond this are forgotten (full again)


class TooManyAnswers(TooSoon):
    """Answers to one session come faster than its rate limit allows."""

    def __init__(self, retry_after: float) -> None:
        message = "answers are coming too fast for this session; wait a moment and send it again"
        super().__init__(message, max(1, math.ceil(retry_after)))


class RateLimitedAnswers:
    """Token buckets keyed by session id; ``clock`` (monotonic seconds) is injectable."""

    def __init__(
        self,
        per_second: float = DEFAULT_ANSWERS_PER_SECOND,
        burst: int = DEFAULT_ANSWER_BURST,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        if per_second <= 0 or burst < 1:
            raise ValueError("the answer rate must be positive and its burst at least 1")
        self.per_second = per_second
        self.burst = burst
        self._clock = clock
        self._buckets: OrderedDict[int, tuple[float, float]] = OrderedDict()  # id -> (tokens, at)
        self._guard = threading.Lock()

    def take(self, session_id: int) -> None:
        """Spend one answer of the session's bucket, or raise ``TooManyAnswers``."""
        now = self._clock()
        with self._guard:
            tokens, at = self._buckets.pop(session_id, (float(self.burst), now))
            tokens = min(float(self.burst), tokens + (now - at) * self.per_second)
            if tokens < 1.0:
                self._buckets[session_id] = (tokens, now)
                raise TooManyAnswers((1.0 - tokens) / self.per_second)
            self._buckets[session_id] = (tokens - 1.0, now)
            while len(self._buckets) > MAX_TRACKED_SESSIONS:
                self._buckets.popitem(last=False)
