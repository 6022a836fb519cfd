import math

import pytest
from scipy import stats as scipy_stats

from app.services.analysis.group_statistics import compare_groups, dunn_holm, kruskal_wallis, samples_of, summary_table

THREE = {"a": [1.0, 2.0, 3.0], "b": [4.0, 5.0, 6.0], "c": [7.0, 8.0, 9.0]}


def test_kruskal_wallis_matches_the_hand_computed_h():
    # ranks 1..9 without ties: H = 12 / (9 * 10) * (6² + 15² + 24²) / 3 - 3 * 10 = 7.2, df 2
    result = kruskal_wallis(THREE)
    assert result.applicable and result.df == 2
    assert result.h == pytest.approx(7.2)
    assert result.p == pytest.approx(math.exp(-7.2 / 2))  # chi-square with 2 df


def test_kruskal_wallis_with_ties_equals_scipy():
    samples = {"x": [0, 0, 1, 3, 3], "y": [1, 2, 2, 5], "z": [4, 4, 6, 7, 7, 9]}
    expected = scipy_stats.kruskal(*samples.values())
    result = kruskal_wallis(samples)
    assert (result.h, result.p) == pytest.approx((expected.statistic, expected.pvalue))


def test_dunn_matches_the_hand_computed_z_tests_and_holm_adjusts_them():
    # mean ranks 2, 5, 8; sigma = sqrt(9 * 10 / 12 * (1/3 + 1/3)) = sqrt(5)
    result = dunn_holm(THREE)
    assert result.applicable and result.groups == ("a", "b", "c")
    raw = {(a, b): p for a, b, p, _ in result.pairs()}
    assert raw[("a", "b")] == pytest.approx(2 * scipy_stats.norm.sf(3 / math.sqrt(5)))
    assert raw[("a", "c")] == pytest.approx(2 * scipy_stats.norm.sf(6 / math.sqrt(5)))
    holm = {(a, b): p for a, b, _, p in result.pairs()}
    assert holm[("a", "c")] == pytest.approx(3 * raw[("a", "c")])  # smallest p times 3
    assert holm[("a", "b")] == holm[("b", "c")] == pytest.approx(2 * raw[("a", "b")])


def test_dunn_matrices_are_symmetric_and_holm_is_never_below_raw():
    samples = {"x": [3, 5, 5, 8, 13, 2], "y": [9, 12, 15, 11, 10], "z": [1, 2, 2, 4, 3, 6, 1]}
    result = dunn_holm(samples)
    n = len(result.groups)
    for i in range(n):
        assert result.p_raw[i][i] == 1.0
        for j in range(n):
            assert result.p_raw[i][j] == result.p_raw[j][i] and result.p_holm[i][j] == result.p_holm[j][i]
            assert result.p_holm[i][j] >= result.p_raw[i][j] - 1e-12


@pytest.mark.parametrize(
    ("samples", "reason"),
    [
        ({}, "at least two groups"),
        ({"only": [1.0, 2.0, 3.0]}, "at least two groups"),
        ({"a": [1.0, 2.0], "empty": []}, "at least two groups"),
        ({"a": [4.0, 4.0], "b": [4.0, 4.0, 4.0]}, "identical"),
    ],
)
def test_degenerate_input_is_not_applicable_instead_of_an_error(samples, reason):
    kruskal, dunn = kruskal_wallis(samples), dunn_holm(samples)
    assert not kruskal.applicable and kruskal.h is None and reason in kruskal.reason
    assert not dunn.applicable and dunn.pairs() == [] and reason in dunn.reason


def test_summary_table_reports_mean_population_sd_and_n_per_group_and_metric():
    groups = {
        "jpal": [{"deaths": 1, "steps": 10}, {"deaths": 3, "steps": 14}],
        "parenting": [{"deaths": 5, "steps": 9}],
    }
    table = summary_table(groups, ["deaths", "steps"])
    assert table.groups == ("jpal", "parenting") and table.metrics == ("deaths", "steps")
    jpal = table.cell("deaths", "jpal")
    assert (jpal.mean, jpal.sd, jpal.n) == (2.0, 1.0, 2) and jpal.ci95 is not None
    single = table.cell("steps", "parenting")
    assert (single.mean, single.n, single.ci95) == (9.0, 1, None)
    assert math.isnan(summary_table({"none": []}, ["deaths"]).cell("deaths", "none").mean)


def test_compare_groups_tests_every_metric_and_skips_rows_without_it():
    groups = {"a": [{"deaths": 0}, {"deaths": 1}, {}], "b": [{"deaths": 5}, {"deaths": 6}]}
    assert samples_of(groups, "deaths") == {"a": [0.0, 1.0], "b": [5.0, 6.0]}
    comparisons = compare_groups(groups, ["deaths", "steps"])
    assert [c.metric for c in comparisons] == ["deaths", "steps"]
    assert comparisons[0].kruskal.applicable and comparisons[0].label == "training deaths"
    assert not comparisons[1].kruskal.applicable  # no group has steps
