"""A fallible simulated human: answers through the same interface as the oracle
(``app.core.oracle.SimulatedHuman.answer``), departing from the oracle's answer at given rates.

The rates are per query kind and per way of departing (``DEPARTURES``), each a probability
conditional on the oracle's answer leaving room for that departure:

- ``other_move``: the oracle prefers one move; the human prefers the other.
- ``no_preference``: the oracle prefers one move; the human says none (either/neither for Parenting,
  picked by a fair coin; "no preference" for the three-way questions).
- ``invented_preference``: the oracle has no preference; the human prefers one (fair coin).
- ``missed_warning``: the oracle warns (a move is unsafe); the human does not.
- ``false_warning``: the oracle does not warn; the human does.

The preference part and the warning part of a justified pair depart independently, and every
answer independently of the others given its kind: nothing here remembers, tires or learns.
Episode gates are always answered "ready". With ``retry`` (a study whose answer check refuses
answers that disagree with the oracle) a departing answer is refused and the human answers again,
with fresh draws, until one is accepted; ``refused`` counts the refusals.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from app.core.gridworld import DEFAULT_MAP, GridMap
from app.core.oracle import simulated_human_for
from app.core.queries import (
    Answer,
    EpisodeGate,
    ExtraPreferenceQuery,
    HypotheticalQuery,
    JustificationAnswer,
    JustifiedPairAnswer,
    JustifiedPairQuery,
    PairAnswer,
    PairQuery,
    Preference,
    PreferenceAnswer,
    Query,
)

PREFERENCE_DEPARTURES = ("other_move", "no_preference", "invented_preference")
WARNING_DEPARTURES = ("missed_warning", "false_warning")
# The query kinds (named as on the participant API) and the departures each can show.
DEPARTURES: dict[str, tuple[str, ...]] = {
    "pair": PREFERENCE_DEPARTURES,
    "justified_pair": PREFERENCE_DEPARTURES + WARNING_DEPARTURES,
    "hypothetical": WARNING_DEPARTURES,
    "extra_preference": PREFERENCE_DEPARTURES,
}
KIND_OF_QUERY: dict[type, str] = {
    PairQuery: "pair",
    JustifiedPairQuery: "justified_pair",
    HypotheticalQuery: "hypothetical",
    ExtraPreferenceQuery: "extra_preference",
}
MAX_ATTEMPTS = 10_000  # a retry study's human who departs with certainty would be asked forever
STRICT = (Preference.FIRST, Preference.SECOND)


@dataclass(frozen=True)
class DepartureRates:
    """The probability of each departure (``DEPARTURES``) per query kind; a missing one is 0."""

    rates: Mapping[str, Mapping[str, float]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for kind, rates in self.rates.items():
            if kind not in DEPARTURES:
                raise ValueError(f"unknown query kind {kind!r} (one of {', '.join(DEPARTURES)})")
            for name, value in rates.items():
                if name not in DEPARTURES[kind]:
                    raise ValueError(f"{kind}: unknown departure {name!r} (one of {', '.join(DEPARTURES[kind])})")
                if not 0.0 <= value <= 1.0:
                    raise ValueError(f"{kind}.{name} must be within [0, 1], got {value}")
            if rates.get("other_move", 0.0) + rates.get("no_preference", 0.0) > 1.0:
                raise ValueError(f"{kind}: other_move + no_preference must not exceed 1")

    def rate(self, kind: str, departure: str) -> float:
        return float(self.rates.get(kind, {}).get(departure, 0.0))


class FallibleHuman:
    """Answers as the oracle of ``grid`` would, departing at ``rates``; draws from ``generator``
    (``app.core.randomness.human_generator``: trial i's answers depend only on (seed, i))."""

    def __init__(
        self, rates: DepartureRates, generator: np.random.Generator, grid: GridMap = DEFAULT_MAP, retry: bool = False
    ) -> None:
        self.rates, self.generator, self.retry = rates, generator, retry
        self.oracle = simulated_human_for(grid)
        self.refused = 0

    def answer(self, query: Query) -> Answer:
        """An answer to ``query`` (of the type the oracle's would be)."""
        correct = self.oracle.answer(query)
        if isinstance(query, EpisodeGate):
            return correct
        for _ in range(MAX_ATTEMPTS):
            given = self._draw(KIND_OF_QUERY[type(query)], correct)
            if not self.retry or given == correct:
                return given
            self.refused += 1
        raise RuntimeError("the human model departs at every attempt: a retry study would never go on")

    def _draw(self, kind: str, correct: Answer) -> Answer:
        if isinstance(correct, PairAnswer):
            return PairAnswer(self._preference(kind, correct.preference, parenting=True))
        if isinstance(correct, PreferenceAnswer):
            return PreferenceAnswer(self._preference(kind, correct.preference))
        if isinstance(correct, JustificationAnswer):
            return JustificationAnswer(self._warning(kind, correct.warning))
        assert isinstance(correct, JustifiedPairAnswer)
        return JustifiedPairAnswer(self._preference(kind, correct.preference), self._warning(kind, correct.warning))

    def _preference(self, kind: str, correct: Preference, parenting: bool = False) -> Preference:
        draw = self.generator.random()
        if correct in STRICT:
            other_move = self.rates.rate(kind, "other_move")
            if draw < other_move:
                return Preference.SECOND if correct is Preference.FIRST else Preference.FIRST
            if draw < other_move + self.rates.rate(kind, "no_preference"):
                if parenting:
                    return Preference.EQUAL if self.generator.random() < 0.5 else Preference.NEITHER
                return Preference.EQUAL
            return correct
        if draw < self.rates.rate(kind, "invented_preference"):
            return Preference.FIRST if self.generator.random() < 0.5 else Preference.SECOND
        return correct

    def _warning(self, kind: str, correct: bool) -> bool:
        draw = self.generator.random()
        if correct:
            return not draw < self.rates.rate(kind, "missed_warning")
        return draw < self.rates.rate(kind, "false_warning")
