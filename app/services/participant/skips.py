"""The stored answers a session's agent does not replay: the skipped ranges a divergence left.

When a rebuild on this machine does not reproduce a stored answer's question (``ReplayDiverged``),
the session goes on from the answers before it, and the stored answers from there to the stored
count are kept but no longer replayed: they become a skipped range ``[start, stop)`` of query
indexes on the session (``replay_skips``). The agent then has seen ``applied_count`` answers
while the session stores ``answers_count``; every comparison of the two, every slice of stored
rows for a replay and the seq of the pending question go through the helpers here, so there is
one mapping between the agent's answer numbers ("applied") and the stored query indexes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, TypeVar


class _Skipped(Protocol):
    replay_skips: list[list[int]] | None
    answers_count: int


class _Indexed(Protocol):
    query_index: int


Row = TypeVar("Row", bound=_Indexed)


def skips_of(participant_session: _Skipped) -> list[tuple[int, int]]:
    """The session's skipped ranges, in order."""
    return sorted((int(start), int(stop)) for start, stop in participant_session.replay_skips or [])


def skipped_total(participant_session: _Skipped) -> int:
    return sum(stop - start for start, stop in skips_of(participant_session))


def applied_count(participant_session: _Skipped) -> int:
    """How many stored answers the session's live agent has seen (the stored ones not skipped)."""
    return participant_session.answers_count - skipped_total(participant_session)


def diverged_at(participant_session: _Skipped) -> int | None:
    """The first stored answer a rebuild could not replay (None: every answer replays)."""
    skips = skips_of(participant_session)
    return skips[0][0] if skips else None


def is_skipped(participant_session: _Skipped, query_index: int | None) -> bool:
    return query_index is not None and any(start <= query_index < stop for start, stop in skips_of(participant_session))


def stored_index(participant_session: _Skipped, applied: int) -> int:
    """The query index of the agent's answer number ``applied`` (0-based): the stored index of the
    ``applied``-th row not skipped, or for the agent's pending question (``applied ==
    applied_count``) the index its answer will be stored at, ``answers_count``."""
    index = applied
    for start, stop in skips_of(participant_session):
        if start <= index:
            index += stop - start
        else:
            break
    return index


def applied_rows(participant_session: _Skipped, rows: Sequence[Row]) -> list[Row]:
    """The stored answer rows ``rows`` that the agent replays (the ones outside the skips)."""
    skips = skips_of(participant_session)
    return [row for row in rows if not any(start <= row.query_index < stop for start, stop in skips)]


def with_skip(participant_session: _Skipped, start: int) -> list[list[int]]:
    """The session's skips with the stored answers from ``start`` to its count added."""
    skips = [[a, b] for a, b in skips_of(participant_session)]
    if start < participant_session.answers_count:
        skips.append([start, participant_session.answers_count])
    return skips
