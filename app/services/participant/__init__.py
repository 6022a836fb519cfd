"""Participant sessions: the core agent driven by answers stored in the database, and the
protocol pages around its training (the ``protocol`` subpackage).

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
- ``state``: the state JSON the participant page shows; ``wire``: the JSON shapes of queries
  and answers on the participant API;
- ``submission``: an answer as the client sent it; ``errors``: what can go wrong;
- ``idle``: sessions that time out; ``answer_limits``: how fast one session may answer;
- ``protocol``: consent, instructions, practice, questionnaire and debrief (its own package).

It may import ``app.core``, ``app.db`` and ``operations``; it knows no HTTP. The names below are
loaded when first asked for (``__getattr__``), not when the package is: a command that needs only
``transactions`` or ``tokens`` (``jpal export``, ``jpal admin``) would otherwise import the
agent, and with it torch, for seconds of nothing.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from app.services import lazy_exports

if TYPE_CHECKING:
    from app.services.participant.answer_limits import RateLimitedAnswers as RateLimitedAnswers
    from app.services.participant.creation import ANSWER_CHECK_MODES as ANSWER_CHECK_MODES
    from app.services.participant.creation import SESSION_NUMERICS as SESSION_NUMERICS
    from app.services.participant.creation import NewSession as NewSession
    from app.services.participant.creation import SessionPlan as SessionPlan
    from app.services.participant.creation import new_session as new_session
    from app.services.participant.errors import InvalidAnswer as InvalidAnswer
    from app.services.participant.errors import InvalidLanguage as InvalidLanguage
    from app.services.participant.errors import QueryOutOfOrder as QueryOutOfOrder
    from app.services.participant.errors import SessionBroken as SessionBroken
    from app.services.participant.errors import SessionClosed as SessionClosed
    from app.services.participant.errors import SessionNotFound as SessionNotFound
    from app.services.participant.live import config_of as config_of
    from app.services.participant.live import grid_of as grid_of
    from app.services.participant.live import new_agent as new_agent
    from app.services.participant.live import numerics_of as numerics_of
    from app.services.participant.live import rebuild as rebuild
    from app.services.participant.manager import RETRY_MESSAGE as RETRY_MESSAGE
    from app.services.participant.manager import SessionManager as SessionManager
    from app.services.participant.submission import MAX_RESPONSE_MS as MAX_RESPONSE_MS
    from app.services.participant.submission import AnswerSubmission as AnswerSubmission
    from app.services.participant.tokens import hash_token as hash_token
    from app.services.participant.tokens import new_token as new_token
    from app.services.participant.wire import SIMULATED_HEADER as SIMULATED_HEADER

# each submodule and the public names it gives the package (loaded when first asked for)
_EXPORTS: dict[str, tuple[str, ...]] = {
    "answer_limits": ("RateLimitedAnswers",),
    "creation": (
        "ANSWER_CHECK_MODES",
        "NewSession",
        "SESSION_NUMERICS",
        "SessionPlan",
        "new_session",
    ),
    "errors": (
        "InvalidAnswer",
        "InvalidLanguage",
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
        "AnswerSubmission",
        "MAX_RESPONSE_MS",
    ),
    "tokens": (
        "hash_token",
        "new_token",
    ),
    "wire": ("SIMULATED_HEADER",),
}
__getattr__ = lazy_exports(__name__, _EXPORTS)


__all__ = [
    "ANSWER_CHECK_MODES",
    "MAX_RESPONSE_MS",
    "RETRY_MESSAGE",
    "SESSION_NUMERICS",
    "SIMULATED_HEADER",
    "AnswerSubmission",
    "InvalidAnswer",
    "InvalidLanguage",
    "NewSession",
    "QueryOutOfOrder",
    "RateLimitedAnswers",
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
