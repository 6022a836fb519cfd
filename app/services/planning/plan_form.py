"""The dashboard's planning form: its fields parsed into a ``PlanRequest`` (``parse_plan_form``,
each bad value a ``PlanFormError`` naming its field) and the human model it names resolved
(``human_model_of``: the perfect oracle, a study's fitted model, or a model given as JSON).
``app.services.planning.jobs`` runs what it gives."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass

from sqlalchemy.orm import Session, sessionmaker

from app.core.algorithms import Q_LEARNING, SIMULATED_ALGORITHMS, Setting
from app.db import MAX_SEED
from app.db import plan_jobs as queries
from app.errors import Invalid
from app.services.planning.model import HumanModel, ModelError, model_from_json
from app.services.planning.plan import PlanRequest
from app.services.planning.pool import PLAN_COUNTERS

Factory = sessionmaker[Session]

PLAN_ALGORITHMS: tuple[str, ...] = tuple(a for a in SIMULATED_ALGORITHMS if a != Q_LEARNING)
HUMANS: tuple[str, ...] = ("oracle", "study", "json")
MAX_POOL_TRIALS = 2000
MAX_STUDIES = 20_000
MAX_SIZES = 12
MAX_SIZE = 10_000
MAX_MODEL_BYTES = 32_000  # within the server's 64 KiB body limit, with the other fields


class PlanFormError(Invalid):
    """A field of the planning form that cannot be used; the message starts with its name."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field = field


@dataclass(frozen=True)
class PlanForm:
    """The planning form's fields as sent (strings; several algorithms and counters)."""

    algorithms: Sequence[str] = ()
    counters: Sequence[str] = ()
    human: str = "oracle"
    study_id: str = ""
    model_json: str = ""
    setting: str = Setting.CONSERVATIVE.value
    answer_check: str = "accept"
    sizes: str = "8,16,32,64,128"
    alpha: str = "0.05"
    target: str = "0.8"
    pool_trials: str = "200"
    studies: str = "1000"
    rate: str = ""
    seed: str = "0"


@dataclass(frozen=True)
class ParsedPlan:
    request: PlanRequest
    rate: float | None
    human: str  # what the page says of the human: "perfect oracle", "fitted from study x", ...


def parse_plan_form(form: PlanForm, model: HumanModel | None, human_label: str) -> ParsedPlan:
    """The plan the form asks for, with the human model already resolved (``human_model_of``)."""
    algorithms = tuple(dict.fromkeys(a.strip().lower() for a in form.algorithms if a.strip()))
    for name in algorithms:
        if name not in PLAN_ALGORITHMS:
            raise PlanFormError("algorithms", f"{name[:40]!r} is not one of {', '.join(PLAN_ALGORITHMS)}")
    if len(algorithms) < 2:
        raise PlanFormError("algorithms", "choose at least two algorithms to compare")
    counters = tuple(dict.fromkeys(c.strip() for c in form.counters if c.strip()))
    if not counters:
        raise PlanFormError("counters", "choose at least one counter")
    for name in counters:
        if name not in PLAN_COUNTERS:
            raise PlanFormError("counters", f"{name[:40]!r} is not one of {', '.join(PLAN_COUNTERS)}")
    if form.setting not in {s.value for s in Setting}:
        raise PlanFormError("setting", f"must be one of {', '.join(s.value for s in Setting)}")
    if form.answer_check not in ("accept", "retry"):
        raise PlanFormError("answer_check", "must be accept or retry")
    if form.answer_check == "retry" and model is None:
        raise PlanFormError("answer_check", "retry needs a human model (the perfect oracle is never refused)")
    if "minutes" in counters and (model is None or not any(k.response_ms for k in model.kinds.values())):
        raise PlanFormError("counters", "the minutes counter needs a human model with response times")
    request = PlanRequest(
        algorithms=algorithms,
        counters=counters,
        sizes=_sizes(form.sizes),
        setting=Setting(form.setting),
        model=model,
        retry=form.answer_check == "retry",
        pool_trials=_whole(form.pool_trials, "pool_trials", 2, MAX_POOL_TRIALS),
        seed=_whole(form.seed, "seed", 0, MAX_SEED),
        alpha=_fraction(form.alpha, "alpha"),
        studies=_whole(form.studies, "studies", 1, MAX_STUDIES),
        target=_fraction(form.target, "target"),
    )
    try:
        request.check()
    except ValueError as error:  # what the fields above do not already catch
        raise PlanFormError("plan", str(error)) from None
    rate = None
    if form.rate.strip():
        rate = _number(form.rate, "rate")
        if rate < 0:
            raise PlanFormError("rate", "must be at least 0")
    return ParsedPlan(request, rate, human_label)


def _whole(text: str, field: str, low: int, high: int) -> int:
    try:
        value = int(text.strip())
    except ValueError:
        raise PlanFormError(field, f"{text.strip()[:40]!r} is not a whole number") from None
    if not low <= value <= high:
        raise PlanFormError(field, f"must be within [{low}, {high}]")
    return value


def _number(text: str, field: str) -> float:
    try:
        value = float(text.strip())
    except ValueError:
        raise PlanFormError(field, f"{text.strip()[:40]!r} is not a number") from None
    if not math.isfinite(value):
        raise PlanFormError(field, "must be a finite number")
    return value


def _fraction(text: str, field: str) -> float:
    value = _number(text, field)
    if not 0.0 < value < 1.0:
        raise PlanFormError(field, f"must be within (0, 1), got {value}")
    return value


def _sizes(text: str) -> tuple[int, ...]:
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items:
        raise PlanFormError("sizes", "give at least one size per arm (e.g. 8,16,32)")
    if len(items) > MAX_SIZES:
        raise PlanFormError("sizes", f"at most {MAX_SIZES} sizes")
    sizes = sorted({_whole(item, "sizes", 2, MAX_SIZE) for item in items})
    if len(sizes) != len(items):
        raise PlanFormError("sizes", "a size is repeated")
    return tuple(sizes)


def human_model_of(form: PlanForm, factory: Factory, uploaded: bytes | None = None) -> tuple[HumanModel | None, str]:
    """The form's human model and how the page names it. The caller has checked that the account
    may read ``form.study_id``'s study."""
    if form.human == "oracle":
        return None, "perfect oracle"
    if form.human == "study":
        return study_model(factory, form.study_id)
    if form.human == "json":
        text = form.model_json
        if uploaded:
            if len(uploaded) > MAX_MODEL_BYTES:
                raise PlanFormError("model_file", f"larger than {MAX_MODEL_BYTES // 1000} KB")
            try:
                text = uploaded.decode("utf-8")
            except UnicodeDecodeError:
                raise PlanFormError("model_file", "not UTF-8 text") from None
        return model_of_text(text), "human model given as JSON"
    raise PlanFormError("human", f"must be one of {', '.join(HUMANS)}")


def study_id_of(text: str) -> int:
    """The study a form names (its id), for the access check and the fit."""
    try:
        study_id = int(text.strip())
    except ValueError:
        raise PlanFormError("study_id", "choose a study") from None
    if study_id < 1:
        raise PlanFormError("study_id", "choose a study")
    return study_id


def study_model(factory: Factory, study_id_text: str) -> tuple[HumanModel, str]:
    """The model of the study's finished sessions, as its analysis page shows it."""
    from app.resources import version
    from app.services.planning.fit import study_human_model

    study_id = study_id_of(study_id_text)
    with factory() as db:
        name = queries.study_name(db, study_id)
    if name is None:
        raise PlanFormError("study_id", f"no study has id {study_id}")
    model = study_human_model(factory, name, version())
    if model is None:
        raise PlanFormError("study_id", f"study {name!r} has no finished sessions to fit a human model from")
    return model, f"human model fitted from study {name!r}"


def model_of_text(text: str) -> HumanModel:
    """A pasted or uploaded model, validated (``PlanFormError`` naming the problem)."""
    if not text.strip():
        raise PlanFormError("model_json", "paste a human model's JSON or choose its file")
    if len(text.encode("utf-8")) > MAX_MODEL_BYTES:
        raise PlanFormError("model_json", f"larger than {MAX_MODEL_BYTES // 1000} KB")
    try:
        document = json.loads(text)
    except json.JSONDecodeError as error:
        raise PlanFormError("model_json", f"not a JSON document ({error})") from None
    try:
        return model_from_json(document)
    except ModelError as error:
        raise PlanFormError("model_json", str(error)) from None
