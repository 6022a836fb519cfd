"""Power by simulation: the fast test is the analysis page's test, two identical arms are found
different at about alpha, a clear difference is found, and a bad request is refused."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from app.core.randomness import resampling_generator
from app.services.analysis.group_statistics import dunn_holm, kruskal_wallis
from app.services.planning.pool import read_pool
from app.services.planning.power import check_request, pairwise_p, plan_power

TABLE1 = Path(__file__).resolve().parents[2] / "results" / "table1"


def test_the_fast_test_gives_the_analysis_pages_p_values():
    generator = np.random.default_rng(3)
    samples = [generator.integers(0, 6, size).astype(float) for size in (9, 14, 11)]  # many ties
    named = {f"arm{k}": list(s) for k, s in enumerate(samples)}
    kruskal, dunn = kruskal_wallis(named), dunn_holm(named)
    assert kruskal.p is not None
    two = pairwise_p(samples[:2])
    assert two[(0, 1)] == pytest.approx(kruskal_wallis({"a": named["arm0"], "b": named["arm1"]}).p, rel=1e-9)
    three = pairwise_p(samples)
    for (i, j), p in three.items():
        assert p == pytest.approx(max(kruskal.p, dunn.p_holm[i][j]), rel=1e-9)


def test_identical_values_are_never_found_different():
    assert pairwise_p([np.zeros(5), np.zeros(7)]) == {(0, 1): None}


def test_two_identical_algorithms_are_found_different_at_about_alpha():
    pool = read_pool(TABLE1 / "jpal-ha-conservative.csv")
    plan = plan_power(
        {"jpal-ha": pool, "jpal-ha again": pool},
        ["steps", "deaths"],
        [32],
        resampling_generator("test", "identical arms"),
        alpha=0.05,
        studies=2000,
    )
    by_counter = {point.counter: point for point in plan.points}
    steps_low, steps_high = by_counter["steps"].interval
    assert steps_low <= 0.05 <= steps_high + 0.01, by_counter["steps"]
    assert by_counter["deaths"].power <= 0.06  # a counter of mostly zeros: the test is conservative


def test_a_clear_difference_is_found_and_the_smallest_size_reported():
    low = [{"deaths": d} for d in [0] * 90 + [1] * 10]
    high = [{"deaths": d} for d in [0] * 40 + [1] * 40 + [2] * 20]
    plan = plan_power({"a": low, "b": high}, ["deaths"], [4, 64], resampling_generator("test", "clear"), studies=300)
    powers = {point.size: point.power for point in plan.points}
    assert powers[64] > 0.99
    assert powers[4] < 0.8
    assert plan.smallest_size("deaths", "a", "b") == 64
    assert plan.pool_p[("deaths", "a", "b")] is not None and plan.pool_p[("deaths", "a", "b")] < 1e-6


@pytest.mark.parametrize(
    ("counters", "sizes", "message"),
    [
        (["kills"], [8], "unknown counter 'kills'"),
        (["deaths"], [1, 8], "size 1 per arm is too small"),
        (["deaths"], [], "at least one size"),
    ],
)
def test_a_bad_request_is_refused(counters, sizes, message):
    with pytest.raises(ValueError, match=message):
        check_request(counters, sizes, 0.05, 100, 0.8)
