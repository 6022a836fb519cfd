"""Fitting a human model: known first answers give known rates and intervals; the response-time
fit is the lognormal's maximum likelihood."""

from __future__ import annotations

import math

import pytest

from app.services.planning.fit import Observation, departures_shown, fit_observations
from app.services.planning.proportions import wilson_interval


def _pair(oracle: str, given: str, ms: int = 1000) -> Observation:
    return Observation("pair", (oracle, None), (given, None), ms)


def _hypothetical(oracle: bool, given: bool) -> Observation:
    return Observation("hypothetical", (None, oracle), (None, given), 2000)


def test_each_departure_counts_among_the_questions_that_left_room_for_it():
    assert departures_shown(_pair("first", "second")) == {"other_move": True, "no_preference": False}
    assert departures_shown(_pair("second", "neither")) == {"other_move": False, "no_preference": True}
    assert departures_shown(_pair("either", "first")) == {"invented_preference": True}
    assert departures_shown(_pair("neither", "either")) == {"invented_preference": False}
    justified = Observation("justified_pair", ("none", True), ("none", False), 10)
    assert departures_shown(justified) == {"invented_preference": False, "missed_warning": True}
    assert departures_shown(Observation("episode_gate", (None, None), (None, None), 10)) == {}


def test_known_answers_give_their_rates_with_wilson_intervals():
    observations = (
        [_pair("first", "first")] * 14
        + [_pair("first", "second")] * 4
        + [_pair("second", "either")] * 2
        + [_pair("either", "either")] * 9
        + [_pair("neither", "second")]
        + [_hypothetical(True, True)] * 3
        + [_hypothetical(True, False)]
        + [_hypothetical(False, False)] * 5
    )
    model = fit_observations(observations, {"method": "fit"})
    pair = model.kinds["pair"]
    assert pair.answers == 30
    other = pair.departures["other_move"]
    assert (other.events, other.opportunities, other.rate) == (4, 20, 0.2)
    assert (other.low, other.high) == pytest.approx(wilson_interval(4, 20))
    assert other.low == pytest.approx(0.0807, abs=1e-4) and other.high == pytest.approx(0.4160, abs=1e-4)
    assert pair.departures["no_preference"].rate == pytest.approx(0.1)
    assert pair.departures["invented_preference"].rate == pytest.approx(0.1)
    hypothetical = model.kinds["hypothetical"].departures
    assert (hypothetical["missed_warning"].events, hypothetical["missed_warning"].opportunities) == (1, 4)
    assert (hypothetical["false_warning"].events, hypothetical["false_warning"].opportunities) == (0, 5)
    assert "justified_pair" not in model.kinds  # never asked: not in the model
    assert model.departure_rates().rate("pair", "other_move") == pytest.approx(0.2)


def test_response_times_are_fitted_as_a_lognormal_with_a_check():
    times = [500, 800, 1000, 1200, 2000, 3000, 900, 1100]
    model = fit_observations([_pair("first", "first", ms) for ms in times], {})
    fitted = model.kinds["pair"].response_ms
    assert fitted is not None
    logs = [math.log(t) for t in times]
    mu = sum(logs) / len(logs)
    assert fitted.mu == pytest.approx(mu)
    assert fitted.sigma == pytest.approx(math.sqrt(sum((x - mu) ** 2 for x in logs) / len(logs)))
    assert fitted.n == 8
    assert fitted.ks_p is not None and 0 < fitted.ks_p <= 1
    assert fitted.mean_ms == pytest.approx(math.exp(fitted.mu + fitted.sigma**2 / 2))


def test_a_rate_never_given_room_is_zero_with_the_whole_interval():
    model = fit_observations([_pair("first", "first")], {})
    invented = model.kinds["pair"].departures["invented_preference"]
    assert (invented.rate, invented.low, invented.high, invented.opportunities) == (0.0, 0.0, 1.0, 0)
