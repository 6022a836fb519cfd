"""``new_session`` is the only way a participant session is made, and what it makes."""

from __future__ import annotations

import re
from pathlib import Path

from app.core.algorithms import AgentConfig
from app.core.gridworld import DEFAULT_MAP
from app.db import sessions as stored_sessions
from app.services.participant import SessionPlan, hash_token, new_session
from app.services.participant.events import LogEvent

APP = Path(__file__).resolve().parents[2] / "app"
CREATION = APP / "services" / "participant" / "creation.py"


def test_only_new_session_makes_a_session_row():
    makers = [
        path.relative_to(APP)
        for path in APP.rglob("*.py")
        if re.search(r"\bParticipantSession\(", path.read_text(encoding="utf-8"))
        and "class ParticipantSession(" not in path.read_text(encoding="utf-8")
    ]
    assert makers == [CREATION.relative_to(APP)]


def test_a_new_session_stores_its_token_hash_and_its_opening_question(manager):
    plan = SessionPlan(AgentConfig.for_algorithm("jpal"), "relaxed", "\n".join(DEFAULT_MAP.art), "accept", seed=11)
    with manager.session_factory() as db, db.begin():
        study = stored_sessions.get_or_create_study(db, "made")
        first = new_session(db, study, plan)
        second = new_session(db, study, plan, first.opening)  # the opening reused, as for many links
        rows = [(created.token, created.row.id) for created in (first, second)]
    assert isinstance(first.opening, LogEvent) and second.opening is first.opening
    openings = []
    with manager.session_factory() as db:
        for token, session_id in rows:
            row = stored_sessions.session_by_token_hash(db, hash_token(token))
            assert row is not None and row.id == session_id and token not in (row.token_hash, row.label)
            assert (row.algorithm, row.setting, row.seed, row.answer_check) == ("jpal", "relaxed", 11, "accept")
            (event,) = stored_sessions.events_of(db, session_id)
            assert (event.event_type, event.query_index, event.payload["kind"]) == ("query_served", 0, "episode_gate")
            openings.append({key: value for key, value in event.payload.items() if key != "served_at"})
    assert [manager.state(token)["query"] for token, _ in rows] == openings  # what the agent asks first
