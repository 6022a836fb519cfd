"""Recovery: sessions played through the web app (the participant API, by the real bot code
path with a known human model) are fitted back, and every fitted rate's interval covers the
true rate, every response-time fit its true parameters. Small and seeded: four short sessions
(40 answers each) of a study with the retry answer check, so that the fit reads first attempts."""

from __future__ import annotations

import math

import pytest

from app.services.planning import HumanModel, KindModel, RateEstimate, ResponseTimes
from app.services.planning.fit import fit_study
from tests.services.played_study import played_study

TRUE_RATES = {
    "justified_pair": {
        "other_move": 0.15,
        "no_preference": 0.1,
        "invented_preference": 0.2,
        "missed_warning": 0.25,
        "false_warning": 0.1,
    },
    "hypothetical": {"missed_warning": 0.2, "false_warning": 0.15},
    "extra_preference": {"other_move": 0.2, "no_preference": 0.1, "invented_preference": 0.1},
}
TRUE_TIMES = {"justified_pair": (8.5, 0.6), "hypothetical": (8.0, 0.4), "extra_preference": (7.5, 0.5)}
SEEDS = (11, 12, 13, 14)


def _true_model() -> HumanModel:
    kinds = {
        kind: KindModel(
            {name: RateEstimate.given(rate) for name, rate in rates.items()}, ResponseTimes(*TRUE_TIMES[kind])
        )
        for kind, rates in TRUE_RATES.items()
    }
    return HumanModel(kinds, {"method": "hand", "note": "recovery test"})


@pytest.fixture(scope="module")
def fitted(tmp_path_factory, fresh_database) -> HumanModel:
    with played_study(tmp_path_factory.mktemp("recovery"), fresh_database) as played:
        ids = [
            played.play(
                "jpal-ha", seed=seed, mistakes=0.0, human_model=_true_model(), max_answers=40, answer_check="retry"
            )
            for seed in SEEDS
        ]
        return fit_study(played.factory, "demo", ids)


def test_every_fitted_rate_interval_covers_the_true_rate(fitted):
    checked = 0
    for kind, rates in TRUE_RATES.items():
        for name, truth in rates.items():
            estimate = fitted.kinds[kind].departures[name]
            if estimate.opportunities:
                assert estimate.low <= truth <= estimate.high, (kind, name, estimate)
                checked += 1
    assert checked >= 6  # the short sessions gave room for most departures


def test_response_time_fits_cover_the_true_parameters(fitted):
    for kind, (mu, sigma) in TRUE_TIMES.items():
        times = fitted.kinds[kind].response_ms
        if times is None:
            continue
        assert times.n is not None
        assert abs(times.mu - mu) <= 3 * sigma / math.sqrt(times.n), (kind, times)
        assert abs(times.sigma - sigma) <= 3 * sigma / math.sqrt(2 * times.n), (kind, times)
    assert fitted.kinds["justified_pair"].response_ms is not None


def test_the_fit_names_where_it_came_from(fitted):
    assert fitted.source["study"] == "demo"
    assert len(fitted.source["sessions"]) == len(SEEDS)
    assert fitted.source["first_attempts"] == sum(kind.answers or 0 for kind in fitted.kinds.values())
