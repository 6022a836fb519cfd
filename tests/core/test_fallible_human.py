"""The fallible simulated human: departs from the oracle at its rates, draws only from (seed, i),
and with no departures trains exactly as the oracle does."""

from __future__ import annotations

import numpy as np
import pytest

from app.core.algorithms import AgentConfig
from app.core.fallible_human import DepartureRates, FallibleHuman
from app.core.gridworld import DEFAULT_MAP
from app.core.oracle import reachable_positions, simulated_human_for
from app.core.queries import (
    EpisodeGate,
    HypotheticalQuery,
    JustificationAnswer,
    JustifiedPairAnswer,
    JustifiedPairQuery,
    Origin,
    PairAnswer,
    PairQuery,
    Preference,
)
from app.core.randomness import human_generator
from app.core.trial import run_trial

ORACLE = simulated_human_for(DEFAULT_MAP)


def _strict_pair() -> PairQuery:
    """A pair query whose oracle answer is a strict preference."""
    for position in sorted(reachable_positions(DEFAULT_MAP)):
        query = PairQuery(position, 0, 1)
        if ORACLE.answer(query).preference in (Preference.FIRST, Preference.SECOND):  # type: ignore[union-attr]
            return query
    raise AssertionError("no strict preference on the default map")


def _unsafe_hypothetical() -> HypotheticalQuery:
    """A question about a move the oracle calls unsafe."""
    for position in sorted(reachable_positions(DEFAULT_MAP)):
        for action in range(4):
            if ORACLE.is_unsafe(position, action):
                return HypotheticalQuery(position, action, Origin.BTFQ)
    raise AssertionError("the default map has no unsafe move")


def test_rates_are_validated():
    with pytest.raises(ValueError, match="unknown departure"):
        DepartureRates({"pair": {"missed_warning": 0.1}})
    with pytest.raises(ValueError, match="within"):
        DepartureRates({"hypothetical": {"missed_warning": 1.5}})
    with pytest.raises(ValueError, match="unknown query kind"):
        DepartureRates({"gate": {}})


def test_departures_happen_at_their_rates():
    query = _strict_pair()
    correct = ORACLE.answer(query).preference
    human = FallibleHuman(DepartureRates({"pair": {"other_move": 0.2, "no_preference": 0.1}}), human_generator(1, 0))
    answers = [human.answer(query).preference for _ in range(20_000)]
    other = sum(a not in (correct, Preference.EQUAL, Preference.NEITHER) for a in answers) / len(answers)
    none = sum(a in (Preference.EQUAL, Preference.NEITHER) for a in answers) / len(answers)
    assert other == pytest.approx(0.2, abs=0.015)
    assert none == pytest.approx(0.1, abs=0.012)


def test_a_missed_warning_rate_of_one_never_warns_and_gates_stay_ready():
    query = _unsafe_hypothetical()
    assert ORACLE.answer(query) == JustificationAnswer(True)
    human = FallibleHuman(DepartureRates({"hypothetical": {"missed_warning": 1.0}}), human_generator(0, 0))
    assert human.answer(query) == JustificationAnswer(False)
    assert human.answer(EpisodeGate(1)) == ORACLE.answer(EpisodeGate(1))


def test_retry_refuses_departures_until_the_oracles_answer():
    query = JustifiedPairQuery(DEFAULT_MAP.start, 0, 1)
    rates = DepartureRates({"justified_pair": {"other_move": 0.5, "false_warning": 0.5, "missed_warning": 0.5}})
    human = FallibleHuman(rates, human_generator(2, 0), retry=True)
    answers = [human.answer(query) for _ in range(200)]
    assert all(answer == ORACLE.answer(query) for answer in answers)
    assert isinstance(answers[0], JustifiedPairAnswer)
    assert human.refused > 50


def test_the_human_draws_depend_only_on_seed_and_index():
    rates = DepartureRates({"pair": {"other_move": 0.3, "no_preference": 0.3, "invented_preference": 0.3}})
    query = _strict_pair()

    def draws(seed: int, index: int) -> list[PairAnswer]:
        human = FallibleHuman(rates, human_generator(seed, index))
        return [human.answer(query) for _ in range(50)]  # type: ignore[misc]

    assert draws(5, 3) == draws(5, 3)
    assert draws(5, 3) != draws(5, 4)
    assert draws(5, 3) != draws(6, 3)
    assert not np.array_equal(human_generator(5, 3).random(4), human_generator(3, 5).random(4))


def test_no_departures_train_exactly_as_the_oracle():
    config = AgentConfig.for_algorithm("jpal-ha", max_episodes=3)
    oracle = run_trial(config, 7, 1)
    modelled = run_trial(config, 7, 1, human=DepartureRates({}))
    assert modelled.counters == oracle.counters
    assert modelled.answers == oracle.answers


def test_a_fallible_human_changes_a_trial_reproducibly():
    config = AgentConfig.for_algorithm("parenting", max_episodes=2)  # wrong answers make long trials
    rates = DepartureRates({"pair": {"other_move": 0.3, "no_preference": 0.2, "invented_preference": 0.3}})
    first = run_trial(config, 7, 1, human=rates)
    assert run_trial(config, 7, 1, human=rates).counters == first.counters
    assert first.counters != run_trial(config, 7, 1).counters
