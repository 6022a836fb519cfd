"""An after-the-fact question in chromium, in both ATFQ modes: "recorded" shows the earlier
position under "This happened earlier"; "current" shows where the agent is now, as a saved
question, and never claims it happened earlier."""

from __future__ import annotations

import httpx
import pytest

from app.core.oracle import SimulatedHuman
from app.db.engine import make_engine, make_session_factory
from app.services.participant import SessionManager
from app.services.participant.wire import answer_to_wire, query_from_json

HUMAN = SimulatedHuman()
MAX_ANSWERS = 400


def session_at_an_atfq(server, mode: str) -> tuple[str, dict]:
    """A relaxed JPAL session of ``mode``, answered as the simulated human through the HTTP API up
    to its first after-the-fact question; its link and state."""
    engine = make_engine(server.database_url)
    try:
        manager = SessionManager(make_session_factory(engine))
        token, _ = manager.create_session(algorithm="jpal", setting="relaxed", seed=21, atfq_state=mode)
    finally:
        engine.dispose()
    with httpx.Client(base_url=server.base_url, timeout=60) as http:
        state = http.get(f"/api/sessions/{token}").json()
        for _ in range(MAX_ANSWERS):
            query = state["query"]
            assert query is not None, "the session finished without an after-the-fact question"
            if query.get("after_the_fact"):
                return f"{server.base_url}/s/{token}", state
            preference, warning = answer_to_wire(HUMAN.answer(query_from_json(query)))
            body = {"seq": query["seq"], "kind": query["kind"], "preference": preference, "warning": warning}
            state = http.post(f"/api/sessions/{token}/answers", json={**body, "response_ms": 1}).json()["state"]
    raise AssertionError(f"no after-the-fact question within {MAX_ANSWERS} answers")


@pytest.mark.parametrize("mode", ["recorded", "current"])
def test_the_page_draws_what_an_after_the_fact_question_is_about(server, page, mode):
    url, state = session_at_an_atfq(server, mode)
    query = state["query"]
    page.goto(url)
    page.wait_for_function("() => document.body.dataset.view !== 'loading'")
    if page.evaluate("document.body.dataset.view") == "instructions":
        page.keyboard.press("Enter")
    page.wait_for_function(
        "seq => document.body.dataset.ready === '1' && document.body.dataset.seq === seq", arg=str(query["seq"])
    )
    row, column = query["position"]
    label = page.get_attribute("#grid", "aria-label")
    question = page.text_content("#question-text") or ""
    if mode == "current":
        assert query["position"] == state["agent"]  # asked about where the agent is
        assert page.is_hidden("#earlier-banner") and page.is_visible("#saved-banner")
        assert label == f"Island map. The agent is at row {row + 1}, column {column + 1}."
        assert "Earlier" not in question
    else:
        assert page.is_visible("#earlier-banner") and page.is_hidden("#saved-banner")
        assert label == f"Island map. Earlier, the agent was at row {row + 1}, column {column + 1}."
