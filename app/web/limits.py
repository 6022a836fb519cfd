"""Limits on what one client can make the server do: the size of a request body, and the rate of
failed dashboard logins.

``BodySizeLimit`` is a pure ASGI middleware (it sees the body as it streams in, before any route
parses it): a body over ``MAX_BODY_BYTES``, announced by ``Content-Length`` or found while it
streams without one, gets ``413`` with a one-line JSON message, for the JSON API and forms alike.

Failed logins are counted per (account name, client address) pair and per account name by
``app.services.accounts.login_limits.LoginRateLimiter``, in the database (so the limits hold across server
workers); this module names the keys. Behind a reverse proxy the client address is the proxy's
unless `jpal serve --forwarded-allow-ips` names the proxy (no address is trusted by default).
"""

from __future__ import annotations

import json

from starlette.datastructures import Headers
from starlette.requests import Request
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.services.accounts import LoginRateLimiter

MAX_BODY_BYTES = 64 * 1024
BODY_TOO_LARGE = f"request body too large: at most {MAX_BODY_BYTES // 1024} KiB"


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


def login_keys(request: Request, username: str) -> tuple[str, str]:
    """The rate-limit keys of a login attempt: its (account name, client address) pair, limited
    with a short back-off, and its account name, slowed down past a ceiling."""
    address = request.client.host if request.client else "unknown"
    name = username.casefold()
    return (f"pair:{name}\n{address}", f"user:{name}")


def login_limiter(request: Request) -> LoginRateLimiter:
    """The app's login rate limiter (``app.state.login_limiter``)."""
    limiter: LoginRateLimiter = request.app.state.login_limiter
    return limiter


def too_many_logins(seconds: int) -> str:
    """The message shown when logins are refused for ``seconds``."""
    return f"Too many failed logins. Try again in {seconds} seconds."
