"""The kinds of failure a request can meet, in words that name no protocol.

Services raise these (or a named subclass that says what exactly went wrong, such as
``SessionNotFound``); the web layer alone turns a kind into an HTTP status
(``app.web.api_errors``), the CLI prints the message as its one ``jpal: error:`` line. The
message is one line the user can act on.

They are ``ValueError``\\s: each says that what was asked for cannot be done as asked, which is
how the CLI reports any bad value.
"""

from __future__ import annotations


class AppError(ValueError):
    """A request that cannot be carried out; ``str(error)`` is the one-line reason."""


class NotFound(AppError):
    """What the request names does not exist."""


class StudyNotFound(NotFound):
    """No study has this id (raised by the studies, data and analysis services alike)."""


class Conflict(AppError):
    """The request does not fit the current state of what it names (e.g. a closed session)."""


class Forbidden(AppError):
    """The request names something its sender may not use (e.g. a wrong robot key)."""


class Invalid(AppError):
    """The request itself is malformed or out of range."""


class Unavailable(AppError):
    """Something the request needs is not there right now (a missing optional component)."""


class TooSoon(AppError):
    """The request came sooner than a rate limit allows; ``retry_after`` says how many seconds
    to wait before sending it again."""

    def __init__(self, message: str, retry_after: int) -> None:
        super().__init__(message)
        self.retry_after = retry_after
