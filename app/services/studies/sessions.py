"""What a new session of a study runs, whichever way it is made (a per-session link or the entry
link): the study's probabilities, map and answer check, a seed by the study's seed policy, a
completion code by its code mode, and its idle limit."""

from __future__ import annotations

from sqlalchemy.orm import Session

from app.core.algorithms import SETTING_PROBABILITIES, AgentConfig, Setting
from app.core.gridworld import DEFAULT_MAP
from app.db import entry as db_entry
from app.db.models import Study
from app.services.participant import SessionPlan
from app.services.participant.tokens import new_completion_code
from app.services.studies.seeds import SeedPolicy


def effective_probabilities(study: Study) -> tuple[float, float, float]:
    """(p_BTFQ, p_REC, p_ATFQ) the study's sessions run with."""
    preset = SETTING_PROBABILITIES[Setting(study.setting)]
    values = (study.p_btfq, study.p_rec, study.p_atfq)
    return tuple(d if v is None else v for v, d in zip(values, preset, strict=True))  # type: ignore[return-value]


def seed_policy_of(study: Study) -> SeedPolicy:
    return SeedPolicy(study.seed_policy or "random", tuple(study.seed_list or ()))


def completion_code_for(study: Study) -> str:
    if study.completion_code_mode == "fixed" and study.fixed_completion_code:
        return study.fixed_completion_code
    return new_completion_code()


def plan_without_seed(study: Study, algorithm: str) -> SessionPlan:
    """What the study's sessions of ``algorithm`` run, whatever their seed and code."""
    p_btfq, p_rec, p_atfq = effective_probabilities(study)
    config = AgentConfig.for_algorithm(
        algorithm, study.setting, p_btfq=p_btfq, p_rec=p_rec, p_atfq=p_atfq, atfq_state=study.atfq_state
    )
    return SessionPlan(config, study.setting, study.map_art or "\n".join(DEFAULT_MAP.art), study.answer_check)


def session_plan(db: Session, study: Study, algorithm: str, made_before: int | None = None) -> SessionPlan:
    """The plan of the study's next session of ``algorithm``; ``made_before`` is how many of its
    sessions run that algorithm already (counted here if not given; the seed list needs it)."""
    base = plan_without_seed(study, algorithm)
    policy = seed_policy_of(study)
    if policy.policy == "list" and made_before is None:
        made_before = db_entry.sessions_of_algorithm(db, study.id, algorithm)
    return SessionPlan(
        base.config,
        base.setting,
        base.map_art,
        base.answer_check,
        seed=None if policy.policy == "random" else policy.seed_for(made_before or 0),
        completion_code=completion_code_for(study),
        idle_limit_s=study.idle_limit_min * 60 if study.idle_limit_min else None,
    )
