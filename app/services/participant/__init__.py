"""Participant sessions: the core agent driven by answers stored in the database.

One module per job:

- ``tokens``: participant tokens (only their hash is stored) and completion codes;
- ``creation``: ``new_session``, the only way a session is made;
- ``live``: the live agents (rebuilt from the stored answers, cached per process, caught up
  when another process stored answers) and the per-session locks;
- ``manager``: ``SessionManager``, the answer protocol (read and validate, advance the agent,
  store and commit, then reply) and the reads of a session;
- ``skips``: the stored answers a diverged rebuild no longer replays, and the mapping between
  the agent's answer count and the stored query indexes;
- ``events``: the entries of the session's event log (``LogEvent``);
- ``state``: the state JSON the participant page shows;
- ``submission``: an answer as the client sent it; ``errors``: what can go wrong.

The names below are loaded when first asked for (``__getattr__``), not when the package is: a
command that needs only ``transactions`` or ``tokens`` (``jpal export``, ``jpal admin``) would
otherwise import the agent, and with it torch, for seconds of nothing.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from app.services.participant.creation import ANSWER_CHECK_MODES, NewSession, SessionPlan, new_session
    from app.services.participant.errors import (
        InvalidAnswer,
        QueryOutOfOrder,
        SessionBroken,
        SessionClosed,
        SessionNotFound,
    )
    from app.services.participant.live import config_of, grid_of, new_agent, numerics_of, rebuild
    from app.services.participant.manager import RETRY_MESSAGE, SessionManager
    from app.services.participant.submission import MAX_RESPONSE_MS, AnswerSubmission
    from app.services.participant.tokens import hash_token, new_token

# each submodule and the public names it gives the package
_EXPORTS: dict[str, tuple[str, ...]] = {
    "creation": (
        "ANSWER_CHECK_MODES",
        "NewSession",
        "SessionPlan",
        "new_session",
    ),
    "errors": (
        "InvalidAnswer",
        "QueryOutOfOrder",
        "SessionBroken",
        "SessionClosed",
        "SessionNotFound",
    ),
    "live": (
        "config_of",
        "grid_of",
        "new_agent",
        "numerics_of",
        "rebuild",
    ),
    "manager": (
        "RETRY_MESSAGE",
        "SessionManager",
    ),
    "submission": (
        "MAX_RESPONSE_MS",
        "AnswerSubmission",
    ),
    "tokens": (
        "hash_token",
        "new_token",
    ),
}
_HOMES = {name: module for module, names in _EXPORTS.items() for name in names}


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(import_module(f"{__name__}.{home}"), name)
    globals()[name] = value  # found directly from now on
    return value


__all__ = [
    "ANSWER_CHECK_MODES",
    "MAX_RESPONSE_MS",
    "RETRY_MESSAGE",
    "AnswerSubmission",
    "InvalidAnswer",
    "NewSession",
    "QueryOutOfOrder",
    "SessionBroken",
    "SessionClosed",
    "SessionManager",
    "SessionNotFound",
    "SessionPlan",
    "config_of",
    "grid_of",
    "hash_token",
    "new_agent",
    "new_session",
    "new_token",
    "numerics_of",
    "rebuild",
]
