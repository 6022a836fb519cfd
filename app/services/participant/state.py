"""The state JSON of a session: what the participant page shows (docs/participant-api.md;
``app.web.schemas.SessionState`` is its declared shape)."""

from __future__ import annotations

import math
from datetime import UTC
from typing import Any

from app.core.agent import Agent
from app.core.queries import EpisodeGate
from app.db.models import ParticipantSession, utc_now
from app.services.participant.events import final_counters
from app.services.participant.skips import stored_index
from app.services.participant.wire import grid_json, position_json, query_json


def session_state(participant_session: ParticipantSession, agent: Agent) -> dict[str, Any]:
    """What the participant page shows; the same shape for GET and inside answer responses."""
    counters = agent.counters
    pending = agent.pending
    at_gate = isinstance(pending, EpisodeGate)
    in_episode = pending is not None and not at_gate
    finished = participant_session.status == "finished"
    return {
        "status": participant_session.status,
        "algorithm": participant_session.algorithm,
        "atfq_state": participant_session.atfq_state,
        "episode": pending.episode if isinstance(pending, EpisodeGate) else counters.episodes,
        "episode_steps": agent.env.steps if in_episode else 0,
        "total_steps": counters.steps + (agent.env.steps if in_episode else 0),
        "questions_answered": agent.answers_received - counters.episodes,
        "deaths": counters.deaths,
        "misses": participant_session.misses,
        "optimal_found": agent.optimal_found,
        "completion_code": participant_session.completion_code if finished else None,
        "grid": grid_json(agent.grid),
        "agent": position_json(agent.grid.start if at_gate or pending is None else agent.env.position),
        # The seq is the query index its answer is stored at: the agent's answer count plus the
        # stored answers it skips (app.services.participant.skips).
        "query": None
        if pending is None
        else query_json(pending, stored_index(participant_session, agent.answers_received)),
        "counters": final_counters(agent) if finished else None,
        "idle_timeout_in": idle_timeout_in(participant_session),
    }


def idle_timeout_in(participant_session: ParticipantSession) -> int | None:
    """Whole seconds until the session times out without an answer (None: it cannot), so that
    an open page can look again then and say so without waiting for a key press."""
    last, limit = participant_session.last_activity_at, participant_session.idle_limit_s
    if participant_session.status not in ("created", "running") or last is None or limit is None:
        return None
    last = last if last.tzinfo else last.replace(tzinfo=UTC)  # SQLite: naive UTC
    return max(0, math.ceil(limit - (utc_now() - last).total_seconds()))
