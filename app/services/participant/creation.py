"""The making of a participant session: ``new_session`` is the only way one is made (``jpal
link``, a study's links and the demo all come here).

A new session gets its row (configuration, a seed — random unless given — and the hash of its
token; the token itself is returned once and not stored) and its first log entry, the opening
question of its fresh agent.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass

from sqlalchemy.orm import Session

from app.core.algorithms import AgentConfig, Setting
from app.core.machine import machine_signature
from app.core.numerics import DEFAULT_NUMERICS
from app.db import ANSWER_CHECK_MODES, MAX_SEED
from app.db import sessions as stored_sessions
from app.db.models import ParticipantSession, Study
from app.services.participant.events import LogEvent, opening_event
from app.services.participant.live import new_agent
from app.services.participant.tokens import hash_token, new_completion_code, new_token

# The numerics a new session trains with (stored on its row: a session always replays with the
# numerics it was played with, so changing this never changes a stored session).
SESSION_NUMERICS = DEFAULT_NUMERICS


@dataclass(frozen=True)
class SessionPlan:
    """What a new session runs."""

    config: AgentConfig
    setting: str
    map_art: str
    answer_check: str
    seed: int | None = None  # random if None
    label: str = ""
    completion_code: str | None = None  # a new random one if None
    idle_limit_s: int | None = None  # never times out if None (app.services.participant.idle)

    def __post_init__(self) -> None:
        Setting(self.setting)  # a ValueError for an unknown one
        if self.seed is not None and not 0 <= self.seed <= MAX_SEED:
            raise ValueError(f"seed must be between 0 and {MAX_SEED}")
        if self.answer_check not in ANSWER_CHECK_MODES:
            raise ValueError(f"answer check must be one of {', '.join(ANSWER_CHECK_MODES)}")


@dataclass(frozen=True)
class NewSession:
    """A session just made: its link's token (shown once, not stored), its row and its opening
    log entry (which another new session of the same algorithm may reuse)."""

    token: str
    row: ParticipantSession
    opening: LogEvent


def new_session(db: Session, study: Study, plan: SessionPlan, opening: LogEvent | None = None) -> NewSession:
    """Add a session of ``study`` running ``plan``, in the caller's transaction.

    ``opening`` is the opening entry of an earlier new session of the same algorithm: a fresh
    agent's first question (the first episode gate) comes before any random draw, so one agent
    per algorithm gives every new session's opening event, and making many links does not
    build an agent each.
    """
    token = new_token()
    row = stored_sessions.add_session(db, _session_row(study.id, token, plan))
    if opening is None:
        opening = opening_event(new_agent(row))
    stored_sessions.append_events(db, row, [opening.copy()])
    return NewSession(token, row, opening)


def replan_session(db: Session, participant_session: ParticipantSession, plan: SessionPlan) -> None:
    """Give an unanswered session (locked by the caller) ``plan`` instead of the one it was made
    with: its configuration, a seed, a code, its idle limit, and a fresh opening question in place
    of its log (a session without answers has no other entry that the agent made)."""
    if participant_session.answers_count or participant_session.misses:
        raise ValueError(f"session {participant_session.id} has answers: its plan cannot change")
    fresh = _session_row(participant_session.study_id, "", plan)
    for name in PLAN_COLUMNS:
        setattr(participant_session, name, getattr(fresh, name))
    stored_sessions.delete_events(db, participant_session)
    stored_sessions.append_events(db, participant_session, [opening_event(new_agent(participant_session)).copy()])


# What a plan fills in a session row (the rest is the session's own: token, status, progress).
PLAN_COLUMNS = (
    "algorithm",
    "setting",
    "p_btfq",
    "p_rec",
    "p_atfq",
    "atfq_state",
    "map_art",
    "seed",
    "answer_check",
    "completion_code",
    "idle_limit_s",
    "numerics",
)


def _session_row(study_id: int, token: str, plan: SessionPlan) -> ParticipantSession:
    config = plan.config
    return ParticipantSession(
        study_id=study_id,
        token_hash=hash_token(token),
        label=plan.label,
        algorithm=config.algorithm.value,
        setting=Setting(plan.setting).value,
        p_btfq=config.p_btfq,
        p_rec=config.p_rec,
        p_atfq=config.p_atfq,
        atfq_state=config.atfq_state.value,
        map_art=plan.map_art,
        seed=secrets.randbits(62) if plan.seed is None else plan.seed,
        answer_check=plan.answer_check,
        completion_code=plan.completion_code or new_completion_code(),
        idle_limit_s=plan.idle_limit_s,
        numerics=SESSION_NUMERICS,
        machine=machine_signature().slug,  # where it started; a rebuild elsewhere logs its own
    )


def transient_session(plan: SessionPlan) -> ParticipantSession:
    """An unsaved session row of ``plan`` (seed 0), to build its fresh agent from (a fresh
    agent's opening question comes before any random draw, so the seed does not matter)."""
    config = plan.config
    return ParticipantSession(
        algorithm=config.algorithm.value,
        setting=plan.setting,
        p_btfq=config.p_btfq,
        p_rec=config.p_rec,
        p_atfq=config.p_atfq,
        atfq_state=config.atfq_state.value,
        map_art=plan.map_art,
        seed=0,
        numerics=SESSION_NUMERICS,
    )
