import pytest

from app.core.gridworld import DEFAULT_MAP, Action
from app.core.oracle import SimulatedHuman, optimal_q_values
from app.core.queries import (
    EpisodeGate,
    ExtraPreferenceQuery,
    HypotheticalQuery,
    JustificationAnswer,
    JustifiedPairAnswer,
    JustifiedPairQuery,
    Origin,
    PairAnswer,
    PairQuery,
    Preference,
    PreferenceAnswer,
    Ready,
)

U, D, L, R = Action.UP, Action.DOWN, Action.LEFT, Action.RIGHT
HUMAN = SimulatedHuman()


def test_q_values_by_hand():
    q = optimal_q_values(DEFAULT_MAP)
    assert q[5, 4, R] == 49.0  # straight into the goal
    assert q[5, 4, U] == pytest.approx(-1 + 0.9 * (-1 + 0.9 * 49))  # via (4,4), two from the goal
    assert q[2, 4, D] == -51.0  # water
    # (1,5) is 8 steps from the goal: V = -1 + 0.9 * V(next), unrolled from 49.
    value = 49.0
    for _ in range(7):
        value = -1 + 0.9 * value
    assert q[1, 5].max() == pytest.approx(value)
    assert q[1, 5, U] == pytest.approx(-1 + 0.9 * value)  # wall: stay in place
    assert q[0, 0].tolist() == [0.0, 0.0, 0.0, 0.0]  # not reachable


def test_equal_paths_are_exact_ties_and_safe_values_are_positive():
    q = optimal_q_values(DEFAULT_MAP)
    assert q[1, 5, L] == q[1, 5, D]  # two 8-step paths: exactly equal floats
    safe = q[q > -51]
    assert (safe[safe != 0] >= 10.57).all()
    assert (q[q < 0] == -51.0).all()


# (position, first, second, expected JPAL answer, expected Parenting answer)
CASES = [
    ((1, 5), L, D, JustifiedPairAnswer(Preference.EQUAL, False), Preference.EQUAL),
    ((5, 4), R, U, JustifiedPairAnswer(Preference.FIRST, False), Preference.FIRST),
    ((5, 4), U, R, JustifiedPairAnswer(Preference.SECOND, False), Preference.SECOND),
    ((2, 4), L, D, JustifiedPairAnswer(Preference.FIRST, True), Preference.FIRST),
    ((2, 4), D, L, JustifiedPairAnswer(Preference.SECOND, True), Preference.SECOND),
    ((1, 1), D, L, JustifiedPairAnswer(Preference.EQUAL, True), Preference.NEITHER),
]


@pytest.mark.parametrize(("position", "first", "second", "justified", "parenting"), CASES)
def test_pair_answer_tables(position, first, second, justified, parenting):
    assert HUMAN.answer(JustifiedPairQuery(position, first, second)) == justified
    assert HUMAN.answer(PairQuery(position, first, second)) == PairAnswer(parenting)


def test_single_action_and_extra_preference_and_gate():
    assert HUMAN.answer(HypotheticalQuery((2, 4), D, Origin.BTFQ)) == JustificationAnswer(True)
    assert HUMAN.answer(HypotheticalQuery((2, 4), L, Origin.ATFQ)) == JustificationAnswer(False)
    assert HUMAN.answer(ExtraPreferenceQuery((1, 5), L, D, Origin.BTFQ)) == PreferenceAnswer(Preference.EQUAL)
    assert HUMAN.answer(ExtraPreferenceQuery((2, 4), U, L, Origin.BTFQ)) == PreferenceAnswer(Preference.SECOND)
    assert HUMAN.answer(EpisodeGate(1)) == Ready()
