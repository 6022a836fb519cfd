"""Effect sizes against a hand computation on a small fixed sample."""

import pytest

from app.services.effect_sizes import cliffs_delta, epsilon_squared, kruskal_rows, magnitude, pair_rows
from app.services.group_statistics import compare_groups

# Three groups of one metric, small enough to count by hand.
GROUPS = {
    "parenting": [{"deaths": v} for v in (1, 2, 3)],
    "jpal": [{"deaths": v} for v in (2, 4, 6)],
    "jpal-ha": [{"deaths": v} for v in (7, 8, 9, 10)],
}


def test_cliffs_delta_by_hand():
    # a = 1,2,3 against b = 2,4,6: a > b: 3>2 = 1; a < b: 1<2,1<4,1<6,2<4,2<6,3<4,3<6 = 7; tie: 2=2.
    assert cliffs_delta([1, 2, 3], [2, 4, 6]) == pytest.approx((1 - 7) / 9)
    assert cliffs_delta([7, 8, 9, 10], [1, 2, 3]) == 1.0
    assert cliffs_delta([1, 2], []) is None
    assert magnitude(-6 / 9) == "large" and magnitude(0.1) == "negligible" and magnitude(0.2) == "small"


def test_epsilon_squared_by_hand():
    # Ranks of the 10 values 1,2,3 | 2,4,6 | 7,8,9,10 (ties 2,2 -> 2.5): 1,2.5,4 | 2.5,5,6 | 7,8,9,10.
    # R = 7.5, 13.5, 34; H = 12/(10*11) * (7.5^2/3 + 13.5^2/3 + 34^2/4) - 3*11 = 7.209090...
    # The tie correction: 1 - (2^3 - 2)/(10^3 - 10) = 1 - 6/990.
    h = (12 / 110 * (7.5**2 / 3 + 13.5**2 / 3 + 34**2 / 4) - 33) / (1 - 6 / 990)
    [row] = kruskal_rows(GROUPS, compare_groups(GROUPS, ["deaths"]))
    assert row.h == pytest.approx(h) and row.n == 10
    assert row.epsilon_squared == pytest.approx(h / 9) == pytest.approx(epsilon_squared(h, 10))
    assert epsilon_squared(3.0, 1) is None


def test_every_dunn_pair_gets_its_delta():
    rows = pair_rows(GROUPS, compare_groups(GROUPS, ["deaths"]))
    assert [(r.group_a, r.group_b) for r in rows] == [
        ("parenting", "jpal"),
        ("parenting", "jpal-ha"),
        ("jpal", "jpal-ha"),
    ]
    assert [r.cliffs_delta for r in rows] == pytest.approx([-6 / 9, -1.0, -1.0])
    assert [(r.n_a, r.n_b) for r in rows] == [(3, 3), (3, 4), (3, 4)]
    assert all(0 < r.p_raw <= r.p_holm <= 1 for r in rows)


def test_a_test_that_does_not_apply_has_no_effect_size():
    same = {"a": [{"deaths": 1}], "b": [{"deaths": 1}]}
    [row] = kruskal_rows(same, compare_groups(same, ["deaths"]))
    assert row.epsilon_squared is None and row.note and "identical" in row.note
    assert pair_rows(same, compare_groups(same, ["deaths"])) == []
