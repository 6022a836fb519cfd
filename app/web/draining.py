"""Whether this server process is shutting down, for the responses that never end by themselves.

On SIGTERM (or SIGINT) uvicorn stops accepting and waits up to its graceful timeout for the
requests in flight, then cancels the rest. An open monitor stream (SSE) would hold the whole
grace; it ends as soon as ``shutting_down`` is set, so the grace can be long enough for the
slowest answer (whose cancellation after its commit would lose the reply) without every shutdown
taking that long. The flag is set by a signal handler that wraps uvicorn's own (installed when
the app starts, after uvicorn has put its handler in place), then calls it.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from types import FrameType
from typing import Any

shutting_down = threading.Event()
SIGNALS = (signal.SIGTERM, signal.SIGINT)


def _wrap(previous: Callable[[int, FrameType | None], Any] | int | None) -> Callable[[int, FrameType | None], None]:
    def handler(signum: int, frame: FrameType | None) -> None:
        shutting_down.set()
        if callable(previous):
            previous(signum, frame)
        else:  # no server handler: the signal's own behaviour
            signal.signal(signum, previous or signal.SIG_DFL)
            signal.raise_signal(signum)

    return handler


def watch_signals() -> dict[int, Any]:
    """Set ``shutting_down`` on the shutdown signals, then let the server's handler run; returns
    the handlers replaced."""
    if threading.current_thread() is not threading.main_thread():
        return {}  # signals reach the main thread only (a test's server in a thread has none)
    replaced: dict[int, Any] = {}
    for signum in SIGNALS:
        replaced[signum] = signal.getsignal(signum)
        signal.signal(signum, _wrap(replaced[signum]))
    return replaced


@asynccontextmanager
async def lifespan(_app: Any) -> AsyncIterator[None]:
    """The app's lifespan: watch the signals while it serves, then put the handlers back."""
    shutting_down.clear()
    replaced = watch_signals()
    try:
        yield
    finally:
        if threading.current_thread() is threading.main_thread():
            for signum, handler in replaced.items():
                signal.signal(signum, handler)
