"""The one mapping between a diverged session's stored answers and the ones its agent replays."""

from dataclasses import dataclass

from app.services.participant.skips import (
    applied_count,
    applied_rows,
    diverged_at,
    is_skipped,
    stored_index,
    with_skip,
)


@dataclass
class Session:
    answers_count: int
    replay_skips: list[list[int]] | None = None


@dataclass
class Row:
    query_index: int


def test_without_skips_the_agent_replays_every_stored_answer():
    session = Session(7)
    assert applied_count(session) == 7 and stored_index(session, 7) == 7 and diverged_at(session) is None
    assert [row.query_index for row in applied_rows(session, [Row(i) for i in range(7)])] == list(range(7))


def test_skipped_ranges_map_the_agent_s_answer_numbers_to_stored_query_indexes():
    session = Session(20, [[10, 14], [3, 5]])  # stored out of order: read in order
    assert applied_count(session) == 14
    # the agent's answers 0..2 are stored at 0..2, 3..7 at 5..9, 8.. at 14..
    assert [stored_index(session, i) for i in (0, 2, 3, 7, 8, 13, 14)] == [0, 2, 5, 9, 14, 19, 20]
    kept = [row.query_index for row in applied_rows(session, [Row(i) for i in range(20)])]
    assert kept == [0, 1, 2, 5, 6, 7, 8, 9, 14, 15, 16, 17, 18, 19]
    assert all(stored_index(session, n) == index for n, index in enumerate(kept))
    assert diverged_at(session) == 3
    assert is_skipped(session, 3) and is_skipped(session, 13) and not is_skipped(session, 14)
    assert not is_skipped(session, None)


def test_a_new_skip_runs_from_the_divergent_answer_to_the_stored_count():
    assert with_skip(Session(20, [[3, 5]]), 17) == [[3, 5], [17, 20]]
    assert with_skip(Session(20), 20) == []  # nothing stored from there: nothing to skip
