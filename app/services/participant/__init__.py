"""Participant sessions: the core agent driven by answers stored in the database.

One module per job:

- ``tokens``: participant tokens (only their hash is stored) and completion codes;
- ``creation``: ``new_session``, the only way a session is made;
- ``live``: the live agents (rebuilt from the stored answers, cached per process, caught up
  when another process stored answers) and the per-session locks;
- ``manager``: ``SessionManager``, the answer protocol (read and validate, advance the agent,
  store and commit, then reply) and the reads of a session;
- ``events``: the entries of the session's event log (``LogEvent``);
- ``state``: the state JSON the participant page shows;
- ``submission``: an answer as the client sent it; ``errors``: what can go wrong.
"""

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
