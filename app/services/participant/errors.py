"""What can go wrong with a participant session, named in the app's error vocabulary
(``app.errors``); the web layer maps each kind to its HTTP status."""

from __future__ import annotations

from app.errors import Conflict, Invalid, NotFound


class SessionNotFound(NotFound):
    """No session has this link (or id)."""


class QueryOutOfOrder(Conflict):
    """The answer quotes a question that is not the pending one (stale, future, or answered
    differently before)."""


class SessionClosed(Conflict):
    """The session is finished, abandoned or failed: it takes no more answers."""


class ConsentRequired(Conflict):
    """The study asks for consent (docs/study-protocol.md) and the participant has not agreed:
    the session takes no answers yet."""


class InvalidAnswer(Invalid):
    """The answer does not fit the pending question."""


class SessionBroken(Conflict):
    """The stored answers no longer replay (e.g. a corrupted row); the session is marked failed."""


class InvalidLanguage(Invalid):
    """A language that is not the study's, or that has no catalogue."""


class ReplayDiverged(Exception):
    """Internal: replaying the stored answers on this machine asked another question than the
    one stored answer ``index`` was given to (its ``query_digest``). ``agent`` is the last good
    state: advanced by the answers before it (app.services.participant.live)."""

    def __init__(self, index: int, agent: object) -> None:
        super().__init__(f"the replay asks another question than the one answer {index} was given to")
        self.index = index
        self.agent = agent
