"""The human model file: per query kind, the rate of each way of departing from the oracle's
answer (with its interval and the counts behind it) and the response-time distribution; where it
came from. A small versioned JSON document, fitted (``app.services.planning.fit``) or written by
hand, validated on load with one clear line per problem.

A hand-written file may give a rate as a bare number (``"other_move": 0.1``) and leave out the
response times (a plan then reports no minutes).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from app.core.fallible_human import DEPARTURES, DepartureRates

MODEL_FORMAT = "jpal-human-model"
MODEL_VERSION = 1
GATE_KIND = "episode_gate"  # answered "ready" always: only its response time is modelled
MODEL_KINDS: tuple[str, ...] = (*DEPARTURES, GATE_KIND)
RESPONSE_FAMILIES = ("lognormal",)


class ModelError(ValueError):
    """A human model file that cannot be used (its message is one line naming the problem)."""


@dataclass(frozen=True)
class RateEstimate:
    """One departure's rate: ``events`` of ``opportunities`` (None for a hand-written rate), and
    its 95 % Wilson interval."""

    rate: float
    low: float
    high: float
    events: int | None = None
    opportunities: int | None = None

    @classmethod
    def given(cls, rate: float) -> RateEstimate:
        return cls(rate, rate, rate)

    def as_json(self) -> dict[str, Any]:
        return {
            "rate": self.rate,
            "low": self.low,
            "high": self.high,
            "events": self.events,
            "opportunities": self.opportunities,
        }


@dataclass(frozen=True)
class ResponseTimes:
    """A response-time distribution in milliseconds: lognormal with ``mu``, ``sigma`` of ln(ms);
    ``n`` answers fitted and a Kolmogorov-Smirnov check of the fit (None when written by hand)."""

    mu: float
    sigma: float
    family: str = "lognormal"
    n: int | None = None
    ks_statistic: float | None = None
    ks_p: float | None = None

    @property
    def mean_ms(self) -> float:
        return math.exp(self.mu + self.sigma**2 / 2)

    @property
    def median_ms(self) -> float:
        return math.exp(self.mu)

    def as_json(self) -> dict[str, Any]:
        return {
            "family": self.family,
            "mu": self.mu,
            "sigma": self.sigma,
            "n": self.n,
            "ks_statistic": self.ks_statistic,
            "ks_p": self.ks_p,
        }


@dataclass(frozen=True)
class KindModel:
    """What the model says about one query kind."""

    departures: Mapping[str, RateEstimate] = field(default_factory=dict)
    response_ms: ResponseTimes | None = None
    answers: int | None = None  # first attempts the fit saw

    def departure_probability(self) -> float:
        """The largest chance that one answer of this kind departs (for a retry study's attempts):
        1 - (1 - preference part)(1 - warning part) in the worst situation."""
        rates = {name: estimate.rate for name, estimate in self.departures.items()}
        preference = max(
            rates.get("other_move", 0.0) + rates.get("no_preference", 0.0), rates.get("invented_preference", 0.0)
        )
        warning = max(rates.get("missed_warning", 0.0), rates.get("false_warning", 0.0))
        return 1 - (1 - preference) * (1 - warning)


@dataclass(frozen=True)
class HumanModel:
    """A fitted or hand-written human model (``MODEL_VERSION``)."""

    kinds: Mapping[str, KindModel]
    source: Mapping[str, Any] = field(default_factory=dict)

    def departure_rates(self) -> DepartureRates:
        """The rates the simulated human (``app.core.fallible_human``) answers with."""
        return DepartureRates(
            {
                kind: {name: estimate.rate for name, estimate in model.departures.items()}
                for kind, model in self.kinds.items()
                if kind in DEPARTURES
            }
        )

    def mean_ms(self, kind: str) -> float | None:
        """The expected response time of one answer of ``kind`` (None if the model has none)."""
        model = self.kinds.get(kind)
        return None if model is None or model.response_ms is None else model.response_ms.mean_ms

    def as_json(self) -> dict[str, Any]:
        return {
            "format": MODEL_FORMAT,
            "version": MODEL_VERSION,
            "source": dict(self.source),
            "kinds": {
                kind: {
                    "answers": model.answers,
                    "departures": {name: estimate.as_json() for name, estimate in model.departures.items()},
                    "response_ms": None if model.response_ms is None else model.response_ms.as_json(),
                }
                for kind, model in self.kinds.items()
            },
        }


def mistakes_model(rate: float, note: str = "") -> HumanModel:
    """The hand-written model "mistakes ``rate`` on every kind": each part of an answer (the
    preference, the warning) departs with probability ``rate`` whatever the oracle says (a strict
    preference: half of it the other move, half no preference); no response times."""
    if not 0.0 <= rate <= 1.0:
        raise ModelError(f"mistakes must be within [0, 1], got {rate}")
    per_departure = {
        "other_move": rate / 2,
        "no_preference": rate / 2,
        "invented_preference": rate,
        "missed_warning": rate,
        "false_warning": rate,
    }
    kinds = {
        kind: KindModel({name: RateEstimate.given(per_departure[name]) for name in names})
        for kind, names in DEPARTURES.items()
    }
    return HumanModel(kinds, {"method": "hand", "mistakes": rate, "note": note})


def save_model(model: HumanModel, path: Path) -> None:
    path.write_text(json.dumps(model.as_json(), indent=2) + "\n", encoding="utf-8")


def load_model(path: Path) -> HumanModel:
    """The model in ``path``, validated; ``ModelError`` (one line, naming the file) otherwise."""
    try:
        document = json.loads(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise ModelError(f"{path}: cannot read the human model ({error.strerror or error})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ModelError(f"{path}: not a JSON document ({error})") from None
    try:
        return model_from_json(document)
    except ModelError as error:
        raise ModelError(f"{path}: {error}") from None


def model_from_json(document: object) -> HumanModel:
    """A model from its JSON document; ``ModelError`` naming the first problem."""
    if not isinstance(document, dict) or document.get("format") != MODEL_FORMAT:
        raise ModelError(f'not a human model (expected "format": "{MODEL_FORMAT}")')
    version = document.get("version")
    if version != MODEL_VERSION:
        raise ModelError(f"human model version {version!r} is not supported (this jpal reads version {MODEL_VERSION})")
    kinds = document.get("kinds")
    if not isinstance(kinds, dict):
        raise ModelError('"kinds" must be an object of query kinds')
    source = document.get("source", {})
    if not isinstance(source, dict):
        raise ModelError('"source" must be an object')
    parsed = {str(kind): _kind(str(kind), body) for kind, body in kinds.items()}
    model = HumanModel(parsed, source)
    try:
        model.departure_rates()
    except ValueError as error:
        raise ModelError(str(error)) from None
    return model


def _kind(kind: str, body: object) -> KindModel:
    if kind not in MODEL_KINDS:
        raise ModelError(f"unknown query kind {kind!r} (one of {', '.join(MODEL_KINDS)})")
    if not isinstance(body, dict):
        raise ModelError(f"{kind}: must be an object")
    departures = body.get("departures") or {}
    if not isinstance(departures, dict):
        raise ModelError(f"{kind}.departures must be an object")
    if departures and kind == GATE_KIND:
        raise ModelError(f"{GATE_KIND}: an episode gate has no departures (only response_ms)")
    allowed = DEPARTURES.get(kind, ())
    rates = {}
    for name, value in departures.items():
        if name not in allowed:
            raise ModelError(f"{kind}: unknown departure {name!r} (one of {', '.join(allowed)})")
        rates[str(name)] = _rate(f"{kind}.{name}", value)
    answers = body.get("answers")
    if answers is not None and not (isinstance(answers, int) and answers >= 0):
        raise ModelError(f"{kind}.answers must be a non-negative whole number")
    return KindModel(rates, _response_times(kind, body.get("response_ms")), answers)


def _probability(where: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 <= float(value) <= 1.0:
        raise ModelError(f"{where} must be a number within [0, 1], got {value!r}")
    return float(value)


def _rate(where: str, value: object) -> RateEstimate:
    if not isinstance(value, dict):
        return RateEstimate.given(_probability(where, value))
    rate = _probability(f"{where}.rate", value.get("rate"))
    low = _probability(f"{where}.low", value.get("low", rate))
    high = _probability(f"{where}.high", value.get("high", rate))
    if not low <= rate <= high:
        raise ModelError(f"{where}: needs low <= rate <= high")
    counts = [value.get("events"), value.get("opportunities")]
    for count in counts:
        if count is not None and not (isinstance(count, int) and count >= 0):
            raise ModelError(f"{where}: events and opportunities must be non-negative whole numbers")
    return RateEstimate(rate, low, high, counts[0], counts[1])


def _response_times(kind: str, value: object) -> ResponseTimes | None:
    if value is None:
        return None
    if not isinstance(value, dict):
        raise ModelError(f"{kind}.response_ms must be an object")
    family = value.get("family", "lognormal")
    if family not in RESPONSE_FAMILIES:
        raise ModelError(f"{kind}.response_ms.family {family!r} is not one of {', '.join(RESPONSE_FAMILIES)}")
    mu, sigma = value.get("mu"), value.get("sigma")
    if not all(isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in (mu, sigma)):
        raise ModelError(f"{kind}.response_ms needs finite numbers mu and sigma (of ln milliseconds)")
    assert isinstance(mu, int | float) and isinstance(sigma, int | float)
    if sigma < 0 or mu > 20:
        raise ModelError(f"{kind}.response_ms: sigma must be >= 0 and mu at most 20 (ln ms)")
    n = value.get("n")
    ks_statistic, ks_p = value.get("ks_statistic"), value.get("ks_p")
    return ResponseTimes(
        float(mu),
        float(sigma),
        str(family),
        n if isinstance(n, int) else None,
        float(ks_statistic) if isinstance(ks_statistic, int | float) else None,
        float(ks_p) if isinstance(ks_p, int | float) else None,
    )
