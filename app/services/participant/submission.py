"""An answer as the participant's client sent it."""

from __future__ import annotations

from dataclasses import dataclass

MAX_RESPONSE_MS = 24 * 3600 * 1000


@dataclass(frozen=True)
class AnswerSubmission:
    """An answer as the client sent it (already type-checked by the web layer)."""

    seq: int
    kind: str
    preference: str | None = None
    warning: bool | None = None
    response_ms: int = 0
    preference_ms: int | None = None
    # sent by a simulated participant (`jpal bot`, its X-Jpal-Simulated header): stored with the
    # answer so that the exports mark the session and the quality table does not flag it as a person
    simulated: bool = False

    def key(self, stored_kind: str) -> tuple[str, str | None, bool | None]:
        """What must equal a stored answer's (kind, preference, warning) for this to repeat it:
        the fields the stored question's kind does not take are left out."""
        preference = self.preference if stored_kind in ("pair", "justified_pair", "extra_preference") else None
        warning = self.warning if stored_kind in ("justified_pair", "hypothetical") else None
        return (self.kind, preference, warning)
