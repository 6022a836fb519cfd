"""The questions the agent puts to a human and the answers it accepts.

The agent is a step machine: it emits one ``Query`` at a time and is advanced by one ``Answer``.
A simulated human and a browser participant are two implementations of the same contract: given
a query, produce the answer of the matching type (see ``ANSWER_TYPES``).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

from app.core.gridworld import Position


class Preference(StrEnum):
    """A pairwise preference. EQUAL is "no preference" (JPAL) or "either" (Parenting)."""

    FIRST = "first"
    SECOND = "second"
    EQUAL = "equal"
    NEITHER = "neither"  # Parenting only: both moves are bad


class Origin(StrEnum):
    """What led to a hypothetical-action or extra-preference question."""

    BTFQ = "btfq"
    ATFQ = "atfq"
    DEADLY_PATTERN = "deadly_pattern"


# ---- queries -------------------------------------------------------------------------------


@dataclass(frozen=True)
class EpisodeGate:
    """ "Start the next episode when ready": the human decides when an episode begins."""

    episode: int  # 1-based number of the episode about to start


@dataclass(frozen=True)
class PairQuery:
    """Which of two moves from ``position`` is preferred? (Parenting: first/second/either/neither.)

    ``after_the_fact`` marks an ATFQ about a recorded earlier state rather than the current one.
    """

    position: Position
    first: int
    second: int
    after_the_fact: bool = False


@dataclass(frozen=True)
class JustifiedPairQuery:
    """JPAL / JPAL-HA: a preference between two moves plus "is one of them unsafe?"."""

    position: Position
    first: int
    second: int
    after_the_fact: bool = False


@dataclass(frozen=True)
class HypotheticalQuery:
    """JPAL-HA: "would moving ``action`` from ``position`` have been dangerous?"."""

    position: Position
    action: int
    origin: Origin


@dataclass(frozen=True)
class ExtraPreferenceQuery:
    """JPAL-HA: preference between a known-safe move (``first``) and a new safe one (``second``)."""

    position: Position
    first: int
    second: int
    origin: Origin


Query = EpisodeGate | PairQuery | JustifiedPairQuery | HypotheticalQuery | ExtraPreferenceQuery

# ---- answers -------------------------------------------------------------------------------


@dataclass(frozen=True)
class Ready:
    """Answer to an ``EpisodeGate``."""


@dataclass(frozen=True)
class PairAnswer:
    """Answer to a ``PairQuery`` (Parenting): any of the four preferences."""

    preference: Preference


@dataclass(frozen=True)
class JustifiedPairAnswer:
    """Answer to a ``JustifiedPairQuery``: preference first/second/equal and the warning flag."""

    preference: Preference
    warning: bool


@dataclass(frozen=True)
class JustificationAnswer:
    """Answer to a ``HypotheticalQuery``: True means "yes, that move is dangerous"."""

    warning: bool


@dataclass(frozen=True)
class PreferenceAnswer:
    """Answer to an ``ExtraPreferenceQuery``: first/second/equal."""

    preference: Preference


Answer = Ready | PairAnswer | JustifiedPairAnswer | JustificationAnswer | PreferenceAnswer

ANSWER_TYPES: dict[type, type] = {
    EpisodeGate: Ready,
    PairQuery: PairAnswer,
    JustifiedPairQuery: JustifiedPairAnswer,
    HypotheticalQuery: JustificationAnswer,
    ExtraPreferenceQuery: PreferenceAnswer,
}

THREE_WAY = (Preference.FIRST, Preference.SECOND, Preference.EQUAL)


class AnswerMismatch(ValueError):
    """An answer that does not fit the pending query (wrong type, or a choice it does not allow)."""


def check_answer(query: Query, answer: Answer) -> None:
    """Raise ``AnswerMismatch`` unless ``answer`` is a valid answer to ``query``."""
    expected = ANSWER_TYPES[type(query)]
    if not isinstance(answer, expected):
        raise AnswerMismatch(f"{type(query).__name__} needs a {expected.__name__}, got {type(answer).__name__}")
    if isinstance(answer, JustifiedPairAnswer | PreferenceAnswer) and answer.preference not in THREE_WAY:
        raise AnswerMismatch(f"{answer.preference.value!r} is not a choice here: use first, second or equal")
