"""Effect sizes against a hand computation on a small fixed sample."""

import pytest

from app.services.analysis.effect_sizes import cliffs_delta, epsilon_squared, kruskal_rows, magnitude, pair_rows
from app.services.analysis.group_statistics import compare_groups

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


def test_the_vectorised_delta_of_the_bootstrap_is_cliffs_delta():
    import numpy as np

    from app.services.analysis.effect_sizes import _delta_of_ranks

    rng = np.random.default_rng(5)
    a, b = rng.integers(0, 6, size=(4, 7)), rng.integers(0, 6, size=(4, 9))  # many ties
    by_rows = _delta_of_ranks(a.astype(float), b.astype(float))
    assert by_rows == pytest.approx([cliffs_delta(list(x), list(y)) for x, y in zip(a, b, strict=True)])


def test_intervals_come_from_scipys_bootstrap_with_the_seeded_generator():
    import numpy as np
    from scipy.stats import bootstrap

    from app.core.randomness import resampling_generator
    from app.services.analysis import effect_sizes

    a, b = [1.0, 2, 3, 5, 8, 2, 4], [4.0, 5, 6, 2, 9, 7, 7, 6]
    low, high = effect_sizes.cliffs_delta_interval(a, b, "deaths", "jpal", "jpal-ha")
    expected = bootstrap(
        (np.array(a), np.array(b)),
        lambda x, y: cliffs_delta(list(x), list(y)),  # the by-hand delta, one resample at a time
        n_resamples=2000,
        method="BCa",
        vectorized=False,
        rng=resampling_generator("cliffs_delta", "deaths", "jpal", "jpal-ha"),
    ).confidence_interval
    assert (low, high) == pytest.approx((expected.low, expected.high))
    assert low <= cliffs_delta(a, b) <= high and -1 <= low < high <= 1
    other_pair = effect_sizes.cliffs_delta_interval(a, b, "deaths", "parenting", "jpal-ha")
    assert other_pair != (low, high)  # another key, another stream


# Five or more values per group: enough for an interval.
LARGER = {
    "parenting": [{"deaths": v} for v in (1, 2, 3, 5, 4, 2)],
    "jpal": [{"deaths": v} for v in (2, 4, 6, 3, 5)],
    "jpal-ha": [{"deaths": v} for v in (7, 8, 9, 10, 11, 12)],
}


def test_rows_carry_the_intervals_and_degenerate_or_small_data_have_none():
    [row] = kruskal_rows(LARGER, compare_groups(LARGER, ["deaths"]))
    assert row.epsilon_squared_ci95_low <= row.epsilon_squared <= row.epsilon_squared_ci95_high
    assert row.epsilon_squared_ci95_low < row.epsilon_squared_ci95_high
    assert kruskal_rows(LARGER, compare_groups(LARGER, ["deaths"])) == [row]  # reproducible
    pairs = pair_rows(LARGER, compare_groups(LARGER, ["deaths"]))
    assert pairs[0].cliffs_delta_ci95_low <= pairs[0].cliffs_delta <= pairs[0].cliffs_delta_ci95_high
    # parenting (1..5) lies below jpal-ha (7..12) in every resample: delta is -1 throughout, no interval
    assert pairs[1].cliffs_delta == -1.0 and pairs[1].cliffs_delta_ci95_low is None
    [small] = kruskal_rows(GROUPS, compare_groups(GROUPS, ["deaths"]))  # groups of 3, 3 and 4 values
    assert small.epsilon_squared is not None and small.epsilon_squared_ci95_low is None


@pytest.mark.parametrize("integers", [True, False], ids=["counting", "sorting"])
def test_the_bootstraps_statistics_equal_scipy_and_the_pair_count(integers, monkeypatch):
    import numpy as np
    from scipy.stats import kruskal

    from app.services.analysis import effect_sizes

    rng = np.random.default_rng(9)
    groups = [rng.integers(0, 8, size=(5, n)).astype(float) for n in (6, 9, 7)]  # many ties
    if not integers:
        groups = [g + 0.5 * (g % 2) for g in groups]  # halves: ranked by sorting
    epsilon = effect_sizes._epsilon_of_groups(*groups)
    delta = effect_sizes._delta_of_ranks(groups[0], groups[1])
    for row in range(5):
        samples = [g[row] for g in groups]
        assert epsilon[row] == pytest.approx(kruskal(*samples).statistic / (sum(map(len, samples)) - 1))
        assert delta[row] == pytest.approx(cliffs_delta(list(samples[0]), list(samples[1])))
    same = [np.full((2, 3), 4.0), np.full((2, 4), 4.0)]
    assert list(effect_sizes._epsilon_of_groups(*same)) == [0.0, 0.0]  # all identical: no H, counted as 0
