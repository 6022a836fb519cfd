"""A participant plays a JPAL-HA session in chromium with the keyboard, against `jpal serve`."""

from __future__ import annotations

import httpx
from sqlalchemy import create_engine, select

from app.core.oracle import SimulatedHuman
from app.core.queries import Preference
from app.db.models import ParticipantSession, SessionAnswer, SessionEvent
from app.services.participant import hash_token
from app.services.participant.wire import query_from_json

PAIR_KEYS = {Preference.FIRST: "1", Preference.SECOND: "2", Preference.EQUAL: "e", Preference.NEITHER: "n"}
THREE_WAY_KEYS = {Preference.FIRST: "1", Preference.SECOND: "2", Preference.EQUAL: "0"}
HUMAN = SimulatedHuman()


def keys_for(query: dict) -> list[str]:
    """The keys a participant presses to give the simulated human's answer."""
    kind = query["kind"]
    if kind == "episode_gate":
        return ["Enter"]
    answer = HUMAN.answer(query_from_json(query))
    if kind == "hypothetical":
        return ["w" if answer.warning else "n"]
    if kind == "pair":
        return [PAIR_KEYS[answer.preference]]
    keys = [THREE_WAY_KEYS[answer.preference]]
    if kind == "justified_pair":
        keys.append("w" if answer.warning else "n")
    return keys


def wait_ready(page, previous_seq: int | None) -> dict | None:
    """Wait until the page accepts input for a new question (or shows the completion view)."""
    page.wait_for_function(
        "prev => document.body.dataset.view === 'completion' ||"
        " (document.body.dataset.ready === '1' && document.body.dataset.seq !== String(prev))",
        arg=-1 if previous_seq is None else previous_seq,
        timeout=30_000,
    )
    if page.evaluate("document.body.dataset.view") == "completion":
        return None
    return {"seq": int(page.evaluate("document.body.dataset.seq")), "kind": page.evaluate("document.body.dataset.kind")}


def token_of(url: str) -> str:
    return url.rstrip("/").rsplit("/", 1)[-1]


def test_a_participant_finishes_a_jpal_ha_session_with_the_keyboard(server, page, screenshot_dir):
    url = server.jpal("link", "--algorithm", "jpal-ha", "--seed", "2315").strip()
    token = token_of(url)
    page.goto(url)
    page.wait_for_function("() => document.body.dataset.view !== 'loading'")
    assert page.evaluate("document.body.dataset.view") == "instructions"
    page.screenshot(path=str(screenshot_dir / "instructions.png"))
    page.keyboard.press("Enter")
    shots = {"justified_pair": "preference-question.png", "hypothetical": "hypothetical-question.png"}
    seq = None
    answered = 0
    while (shown := wait_ready(page, seq)) is not None:
        query = httpx.get(f"{server.base_url}/api/sessions/{token}", timeout=60).json()["query"]
        assert (query["seq"], query["kind"]) == (shown["seq"], shown["kind"])  # the page shows the pending one
        if query["kind"] in shots:
            page.screenshot(path=str(screenshot_dir / shots.pop(query["kind"])))
        for key in keys_for(query):
            page.keyboard.press(key)
        seq = query["seq"]
        answered += 1
        assert answered < 400, "the session should have finished long ago"
    code = page.text_content("#completion-code")
    page.screenshot(path=str(screenshot_dir / "completion.png"))

    engine = create_engine(server.database_url)
    with engine.connect() as db:
        session = db.execute(select(ParticipantSession).where(ParticipantSession.token_hash == hash_token(token))).one()
        answers = db.execute(select(SessionAnswer).where(SessionAnswer.session_id == session.id)).all()
        served = db.execute(
            select(SessionEvent.query_index).where(
                SessionEvent.session_id == session.id, SessionEvent.event_type == "query_served"
            )
        ).all()
        finished = db.execute(
            select(SessionEvent.payload).where(
                SessionEvent.session_id == session.id, SessionEvent.event_type == "finished"
            )
        ).one()
    engine.dispose()
    assert session.status == "finished" and code and code.strip() == session.completion_code
    assert sorted(a.query_index for a in answers) == sorted(q.query_index for q in served) == list(range(len(answers)))
    assert all(a.response_ms > 0 for a in answers) and all(a.agreed for a in answers)
    assert finished.payload["optimal_found"] is True
    assert not shots, f"never saw a question of kind {list(shots)}"


def test_a_reload_mid_session_shows_the_same_pending_question(server, page):
    url = server.jpal("link", "--algorithm", "jpal", "--seed", "4745").strip()
    token = token_of(url)
    page.goto(url)
    page.wait_for_function("() => document.body.dataset.view === 'instructions'")
    page.keyboard.press("Enter")
    seq = None
    for _ in range(6):
        shown = wait_ready(page, seq)
        assert shown is not None
        query = httpx.get(f"{server.base_url}/api/sessions/{token}", timeout=60).json()["query"]
        for key in keys_for(query):
            page.keyboard.press(key)
        seq = query["seq"]
    pending = wait_ready(page, seq)
    page.reload()
    after = wait_ready(page, None)
    assert page.evaluate("document.body.dataset.view") == "training"  # no instructions again
    assert after == pending
    assert httpx.get(f"{server.base_url}/api/sessions/{token}", timeout=60).json()["query"]["seq"] == pending["seq"]
