import pytest
import torch
from sqlalchemy import func, select

from app.core.numerics import NUMERICS
from app.core.oracle import SimulatedHuman
from app.db.engine import make_engine, make_session_factory
from app.db.models import ParticipantSession, SessionAnswer, SessionEvent
from app.services.participant import RETRY_MESSAGE, SessionManager, hash_token
from app.services.participant.wire import answer_to_wire, query_from_json
from app.services.simulation.bot import play


def gate_answer(seq: int = 0) -> dict:
    return {"seq": seq, "kind": "episode_gate", "response_ms": 5}


def count(manager: SessionManager, model) -> int:
    with manager._factory() as db:
        return db.scalar(select(func.count()).select_from(model))


@pytest.fixture
def token(manager) -> str:
    return manager.create_session(algorithm="jpal-ha", seed=7)[0]


def test_state_of_a_new_session_is_the_first_episode_gate(client, token):
    state = client.get(f"/api/sessions/{token}").json()
    assert state["status"] == "created" and state["query"] == {"seq": 0, "kind": "episode_gate", "episode": 1}
    assert state["grid"]["rows"] == 7 and state["agent"] == [1, 5] and state["completion_code"] is None


def test_unknown_token_is_404_and_malformed_token_is_422(client):
    unknown = "A" * 32
    assert client.get(f"/api/sessions/{unknown}").status_code == 404
    assert client.post(f"/api/sessions/{unknown}/answers", json=gate_answer()).status_code == 404
    assert client.get(f"/s/{unknown}").status_code == 404
    assert client.get("/api/sessions/short").status_code == 422


@pytest.mark.parametrize(
    "body",
    [
        {"kind": "episode_gate", "response_ms": 5},  # no seq
        {"seq": 0, "kind": "dance", "response_ms": 5},
        {"seq": 0, "kind": "episode_gate", "response_ms": -1},
        {"seq": "zero", "kind": "episode_gate", "response_ms": 5},
        {"seq": 0, "kind": "episode_gate", "response_ms": 5, "extra": 1},
        {"seq": 0, "kind": "justified_pair", "preference": "maybe", "warning": True, "response_ms": 5},
    ],
)
def test_malformed_bodies_are_422_with_a_message(client, token, body):
    response = client.post(f"/api/sessions/{token}/answers", json=body)
    assert response.status_code == 422 and isinstance(response.json()["detail"], str)


def test_an_answer_of_the_wrong_kind_is_422_and_changes_nothing(client, token, manager):
    response = client.post(
        f"/api/sessions/{token}/answers", json={"seq": 0, "kind": "hypothetical", "warning": True, "response_ms": 3}
    )
    assert response.status_code == 422 and "episode_gate" in response.json()["detail"]
    assert client.get(f"/api/sessions/{token}").json()["query"]["seq"] == 0
    assert count(manager, SessionAnswer) == 0


def test_future_and_stale_answers_are_409(client, token):
    assert client.post(f"/api/sessions/{token}/answers", json=gate_answer(3)).status_code == 409
    first = client.post(f"/api/sessions/{token}/answers", json=gate_answer(0)).json()
    query = first["state"]["query"]
    assert query["kind"] == "justified_pair" and query["seq"] == 1
    different = {"seq": 0, "kind": "justified_pair", "preference": "first", "warning": False, "response_ms": 9}
    response = client.post(f"/api/sessions/{token}/answers", json=different)
    assert response.status_code == 409 and "already answered" in response.json()["detail"]


def test_a_repeated_identical_answer_gets_the_same_response_without_training_again(client, token, manager):
    client.post(f"/api/sessions/{token}/answers", json=gate_answer(0))
    pending = client.get(f"/api/sessions/{token}").json()["query"]
    body = {"seq": pending["seq"], "kind": "justified_pair", "preference": "none", "warning": False, "response_ms": 40}
    # make it the simulated human's answer so that retry mode accepts it
    body["preference"], body["warning"] = answer_to_wire(SimulatedHuman().answer(query_from_json(pending)))
    first = client.post(f"/api/sessions/{token}/answers", json=body)
    session_id = next(iter(manager._live))
    calls = manager._live[session_id].policy.training_calls
    again = client.post(f"/api/sessions/{token}/answers", json=body)
    assert first.status_code == again.status_code == 200
    assert again.json() == first.json()
    assert manager._live[session_id].policy.training_calls == calls
    assert count(manager, SessionAnswer) == 2


def test_retry_mode_refuses_a_wrong_answer_and_counts_a_miss(client, token, manager):
    client.post(f"/api/sessions/{token}/answers", json=gate_answer(0))
    pending = client.get(f"/api/sessions/{token}").json()["query"]

    right = SimulatedHuman().answer(query_from_json(pending))
    wrong = {"seq": 1, "kind": "justified_pair", "preference": "first", "warning": not right.warning, "response_ms": 12}
    reply = client.post(f"/api/sessions/{token}/answers", json=wrong).json()
    assert reply["accepted"] is False and reply["message"] == RETRY_MESSAGE
    assert reply["state"]["query"] == pending and reply["state"]["misses"] == 1
    with manager._factory() as db:
        refused = db.scalars(select(SessionEvent).where(SessionEvent.event_type == "answer_refused")).all()
    assert len(refused) == 1 and refused[0].payload["response_ms"] == 12


def test_accept_mode_uses_a_wrong_answer_and_logs_the_disagreement(client, manager):
    token = manager.create_session(algorithm="jpal", seed=7, answer_check="accept")[0]
    client.post(f"/api/sessions/{token}/answers", json=gate_answer(0))
    pending = client.get(f"/api/sessions/{token}").json()["query"]

    right = SimulatedHuman().answer(query_from_json(pending))
    wrong = {"seq": 1, "kind": "justified_pair", "preference": "first", "warning": not right.warning, "response_ms": 12}
    reply = client.post(f"/api/sessions/{token}/answers", json=wrong).json()
    assert reply["accepted"] is True and reply["state"]["query"]["seq"] == 2
    with manager._factory() as db:
        stored = db.scalars(select(SessionAnswer).order_by(SessionAnswer.query_index)).all()
    assert [a.agreed for a in stored] == [True, False]


@pytest.mark.parametrize("algorithm", ["parenting", "jpal", "jpal-ha"])
def test_a_bot_plays_a_session_to_the_end_and_the_log_is_complete(client, manager, algorithm):
    token, session_id = manager.create_session(algorithm=algorithm, seed=3)
    result = play(f"http://testserver/s/{token}", client=client)
    state = result.state
    assert state["status"] == "finished" and state["optimal_found"] and state["completion_code"]
    assert state["counters"]["btfqs"] > 0 and state["query"] is None
    with manager._factory() as db:
        served = db.scalars(
            select(SessionEvent).where(SessionEvent.event_type == "query_served").order_by(SessionEvent.seq)
        ).all()
        answers = db.scalars(select(SessionAnswer).order_by(SessionAnswer.query_index)).all()
        events = db.scalars(select(SessionEvent).order_by(SessionEvent.seq)).all()
        stored = db.get(ParticipantSession, session_id)
    assert [e.query_index for e in served] == [a.query_index for a in answers] == list(range(result.answers))
    assert all(a.response_ms >= 0 and a.agreed for a in answers)
    assert [e.seq for e in events] == list(range(len(events)))
    assert events[-1].event_type == "finished" and stored.status == "finished" and stored.finished_at
    kinds = {e.event_type for e in events}
    assert {"query_served", "answer", "step", "episode_end", "greedy_check", "finished"} <= kinds
    # finished: more answers are refused
    assert client.post(f"/api/sessions/{token}/answers", json=gate_answer(result.answers)).status_code == 409


def test_a_restarted_server_resumes_at_the_same_question_with_the_same_network(client, manager, database_url):
    token, session_id = manager.create_session(algorithm="jpal-ha", seed=11)
    play(f"http://testserver/s/{token}", client=client, max_answers=25)
    before = client.get(f"/api/sessions/{token}").json()
    live = manager._live[session_id]
    # a new process: a new manager with an empty cache over the same database
    engine = make_engine(database_url)
    restarted = SessionManager(make_session_factory(engine))
    after = restarted.state(token)
    assert after["query"] == before["query"] and after["total_steps"] == before["total_steps"]
    rebuilt = restarted._live[session_id]
    for a, b in zip(live.policy.network.parameters(), rebuilt.policy.network.parameters(), strict=True):
        assert torch.equal(a, b)
    assert rebuilt.counters == live.counters
    engine.dispose()


def test_only_the_token_hash_is_stored(manager):
    token, session_id = manager.create_session()
    with manager._factory() as db:
        stored = db.get(ParticipantSession, session_id)
    assert stored.token_hash == hash_token(token) and token not in stored.token_hash
    assert len(token) >= 32  # 192 random bits, URL-safe base64


def test_participant_page_has_security_headers_and_no_inline_script(client, token):
    response = client.get(f"/s/{token}")
    assert response.status_code == 200
    assert "script-src 'self'" in response.headers["content-security-policy"]
    assert response.headers["x-content-type-options"] == "nosniff"
    assert response.headers["referrer-policy"] == "no-referrer"
    assert "<script>" not in response.text and 'src="/static/participant.js"' in response.text


def test_participant_page_loads_the_shared_grid_drawing_before_its_own_script(client, token):
    page = client.get(f"/s/{token}").text
    assert -1 < page.find('src="/static/grid.js"') < page.find('src="/static/participant.js"')
    assert "window.JpalGrid" in client.get("/static/grid.js").text


def test_participant_page_loads_its_api_client_before_its_own_script(client, token):
    page = client.get(f"/s/{token}").text
    assert -1 < page.find('src="/static/participant-api.js"') < page.find('src="/static/participant.js"')
    assert "window.JpalParticipantApi" in client.get("/static/participant-api.js").text


# static/participant.js's parts and the global each defines; plain <script defer> tags run in the
# page's order, so each part must come after the ones it reads (board before questions).
PARTICIPANT_PARTS = [
    ("participant-views.js", "window.JpalParticipantViews"),
    ("participant-board.js", "window.JpalParticipantBoard"),
    ("participant-questions.js", "window.JpalParticipantQuestions"),
]


def test_participant_page_loads_its_parts_in_order_before_its_own_script(client, token):
    page = client.get(f"/s/{token}").text
    names = ["messages.js", "grid.js", *(name for name, _ in PARTICIPANT_PARTS), "participant.js"]
    positions = [page.find(f'src="/static/{name}"') for name in names]
    assert positions[0] > -1 and positions == sorted(positions), dict(zip(names, positions, strict=True))
    for name, defined in PARTICIPANT_PARTS:
        assert defined in client.get(f"/static/{name}").text, name


def test_a_session_stored_with_exact_numerics_is_replayed_with_them(client, manager, database_url):
    """Sessions played before the fast numerics (migration 0004 marks them 'exact'), and those
    played before the lean ones ('fast') or before subnormals were flushed ('lean'), must rebuild
    exactly as they were played: with other numerics their networks would drift apart."""
    networks = {}
    for numerics in ("exact", "fast", "lean", "lean-ftz"):
        token, session_id = manager.create_session(algorithm="jpal-ha", seed=11)
        with manager._factory() as db, db.begin():
            assert db.get(ParticipantSession, session_id).numerics == "lean-ftz"  # what a new session trains with
            db.get(ParticipantSession, session_id).numerics = numerics
        manager.forget_all()
        play(f"http://testserver/s/{token}", client=client, max_answers=25)
        live = manager._live[session_id]
        assert live.policy.speedups is NUMERICS[numerics]
        engine = make_engine(database_url)
        restarted = SessionManager(make_session_factory(engine))
        restarted.state(token)
        rebuilt = restarted._live[session_id]
        engine.dispose()
        assert rebuilt.policy.speedups is NUMERICS[numerics]
        for a, b in zip(live.policy.network.parameters(), rebuilt.policy.network.parameters(), strict=True):
            assert torch.equal(a, b)
        networks[numerics] = [p.detach().clone() for p in live.policy.network.parameters()]
    # the numerics really differ (same seed and answers up to the first divergence)
    assert not all(torch.equal(a, b) for a, b in zip(networks["exact"], networks["fast"], strict=True))
    assert not all(torch.equal(a, b) for a, b in zip(networks["fast"], networks["lean"], strict=True))
