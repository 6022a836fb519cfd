"""Limits on what one client can make the server do: the size of a request body, and the rate of
failed dashboard logins.

``BodySizeLimit`` is a pure ASGI middleware (it sees the body as it streams in, before any route
parses it): a body over ``MAX_BODY_BYTES``, announced by ``Content-Length`` or found while it
streams without one, gets ``413`` with a one-line JSON message, for the JSON API and forms alike.

``LoginRateLimiter`` keeps, in memory, the times of failed logins per account name and per client
address (a sliding window). With several server workers each keeps its own, so the limit is per
worker; behind a reverse proxy the client address is the proxy's unless uvicorn is told to trust
its forwarded headers.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable

from starlette.datastructures import Headers
from starlette.requests import Request
from starlette.types import ASGIApp, Message, Receive, Scope, Send

MAX_BODY_BYTES = 64 * 1024
BODY_TOO_LARGE = f"request body too large: at most {MAX_BODY_BYTES // 1024} KiB"

MAX_LOGIN_FAILURES = 5
LOGIN_WINDOW_SECONDS = 60.0
MAX_TRACKED_KEYS = 10_000


class BodyTooLarge(Exception):
    """Raised to the app by ``receive`` once the body has grown past the limit."""


async def _send_json(send: Send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode("utf-8")
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode("ascii"))]
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


def _declared_length(scope: Scope) -> int | None:
    value = Headers(scope=scope).get("content-length")
    return int(value) if value is not None and value.strip().isdigit() else None


class _BodyGuard:
    """The app's ``receive`` and ``send`` for one request: counts body bytes, and once the body
    is too large, refuses to read on and holds back the app's own answer (ours replaces it)."""

    def __init__(self, receive: Receive, send: Send, max_bytes: int) -> None:
        self._receive = receive
        self._send = send
        self._max_bytes = max_bytes
        self.received = 0
        self.exceeded = False
        self.started = False

    async def receive(self) -> Message:
        if self.exceeded:
            raise BodyTooLarge(BODY_TOO_LARGE)
        message = await self._receive()
        if message["type"] == "http.request":
            self.received += len(message.get("body", b""))
            if self.received > self._max_bytes:
                self.exceeded = True
                raise BodyTooLarge(BODY_TOO_LARGE)
        return message

    async def send(self, message: Message) -> None:
        if self.exceeded and not self.started:
            return
        if message["type"] == "http.response.start":
            self.started = True
        await self._send(message)


class BodySizeLimit:
    """ASGI middleware: ``413 {"detail": ...}`` for a request body over ``max_bytes``."""

    def __init__(self, app: ASGIApp, max_bytes: int = MAX_BODY_BYTES) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = _declared_length(scope)
        if declared is not None and declared > self.max_bytes:
            await _send_json(send, 413, BODY_TOO_LARGE)
            return
        guard = _BodyGuard(receive, send, self.max_bytes)
        try:
            await self.app(scope, guard.receive, guard.send)
        except Exception:
            if not guard.exceeded or guard.started:
                raise
        if guard.exceeded and not guard.started:
            await _send_json(send, 413, BODY_TOO_LARGE)


class LoginRateLimiter:
    """At most ``max_failures`` failed logins per key within ``window_seconds`` (a sliding
    window); ``clock`` (monotonic seconds) is injectable for tests. Thread-safe."""

    def __init__(
        self,
        max_failures: int = MAX_LOGIN_FAILURES,
        window_seconds: float = LOGIN_WINDOW_SECONDS,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.max_failures = max_failures
        self.window_seconds = window_seconds
        self.clock = clock
        self._failures: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def retry_after(self, keys: Iterable[str]) -> int | None:
        """Whole seconds until a login may be tried again if any key is at its limit, else None."""
        now = self.clock()
        waits = []
        with self._lock:
            for key in keys:
                times = self._recent(key, now)
                if len(times) >= self.max_failures:
                    waits.append(times[-self.max_failures] + self.window_seconds - now)
        return max(1, math.ceil(max(waits))) if waits else None

    def record_failure(self, keys: Iterable[str]) -> None:
        """Count one failed login against every key."""
        now = self.clock()
        with self._lock:
            if len(self._failures) >= MAX_TRACKED_KEYS:
                self._forget_old(now)
            for key in keys:
                self._recent(key, now).append(now)

    def _recent(self, key: str, now: float) -> deque[float]:
        times = self._failures.setdefault(key, deque())
        while times and times[0] <= now - self.window_seconds:
            times.popleft()
        return times

    def _forget_old(self, now: float) -> None:
        for key in [k for k, times in self._failures.items() if not times or times[-1] <= now - self.window_seconds]:
            del self._failures[key]
        while len(self._failures) >= MAX_TRACKED_KEYS:  # still full: drop the longest-tracked keys
            del self._failures[next(iter(self._failures))]


def login_keys(request: Request, username: str) -> tuple[str, str]:
    """The rate-limit keys of a login attempt: its account name and its client address."""
    address = request.client.host if request.client else "unknown"
    return (f"user:{username.casefold()}", f"address:{address}")


def login_limiter(request: Request) -> LoginRateLimiter:
    """The app's login rate limiter (``app.state.login_limiter``)."""
    limiter: LoginRateLimiter = request.app.state.login_limiter
    return limiter


def too_many_logins(seconds: int) -> str:
    """The message shown when logins are refused for ``seconds``."""
    return f"Too many failed logins. Try again in {seconds} seconds."
