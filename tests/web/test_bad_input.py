"""Bad input, by hand: every case gets a 4xx with a one-line message and changes nothing.

Complements tests/web/test_participant_api.py (malformed bodies, wrong kind at the first question,
future/stale at the start) and tests/web/test_dashboard.py (the first invalid study forms).
"""

from __future__ import annotations

import csv
import io

import pytest
from sqlalchemy import func, select

from app.core.oracle import SimulatedHuman
from app.db.models import SessionAnswer
from app.services.participant.wire import answer_to_wire, query_from_json
from app.services.simulation.bot import play
from app.services.studies import catalogue as studies
from app.services.studies import form as study_form
from app.services.studies.form import StudyForm
from tests.web.login_helpers import log_in_as

STUDY_FORM = {
    "name": "bad input",
    "description": "",
    "algorithms": ["jpal-ha"],
    "setting": "conservative",
    "p_btfq": "",
    "p_rec": "",
    "p_atfq": "",
    "map_art": "",
    "answer_check": "retry",
    "completion_redirect_url": "",
    "links": "1",
}


def answers_url(token: str) -> str:
    return f"/api/sessions/{token}/answers"


def stored_answers(manager) -> int:
    with manager.session_factory() as db:
        return db.scalar(select(func.count()).select_from(SessionAnswer))


def assert_error(response, status: int, *phrases: str) -> str:
    """``response`` is ``status`` with a one-line ``detail`` containing every phrase; the detail."""
    assert response.status_code == status, response.text
    detail = response.json()["detail"]
    assert isinstance(detail, str) and "\n" not in detail
    for phrase in phrases:
        assert phrase in detail, detail
    return detail


def right_answer(pending: dict) -> dict:
    """The simulated human's answer to the pending query (accepted in retry mode)."""
    preference, warning = answer_to_wire(SimulatedHuman().answer(query_from_json(pending)))
    return {"seq": pending["seq"], "kind": pending["kind"], "preference": preference, "warning": warning}


@pytest.fixture
def token(manager) -> str:
    return manager.create_session(algorithm="jpal-ha", seed=7)[0]


@pytest.fixture
def at_first_pair(client, token) -> dict:
    """The session after its episode gate: the pending query (seq 1, a justified pair)."""
    reply = client.post(answers_url(token), json={"seq": 0, "kind": "episode_gate", "response_ms": 5})
    pending = reply.json()["state"]["query"]
    assert pending["seq"] == 1 and pending["kind"] == "justified_pair"
    return pending


# ---- tokens -------------------------------------------------------------------------------------


def test_an_unknown_token_is_404_with_a_message_everywhere(client):
    unknown = "B" * 43
    assert_error(client.get(f"/api/sessions/{unknown}"), 404, "no session has this link")
    body = {"seq": 0, "kind": "episode_gate", "response_ms": 5}
    assert_error(client.post(answers_url(unknown), json=body), 404, "no session has this link")


@pytest.mark.parametrize(
    ("bad_token", "reason"),
    [
        ("A" * 15, "at least 16 characters"),
        ("A" * 65, "at most 64 characters"),
        ("A" * 20 + "!", "should match pattern"),
        ("A" * 20 + "%00", "should match pattern"),
        ("A" * 20 + "%FF%FE", "should match pattern"),
        ("A" * 20 + ".." + "A" * 4, "should match pattern"),
    ],
)
def test_a_malformed_token_is_422_with_the_reason(client, bad_token, reason):
    assert_error(client.get(f"/api/sessions/{bad_token}"), 422, "token", reason)
    body = {"seq": 0, "kind": "episode_gate", "response_ms": 5}
    assert_error(client.post(answers_url(bad_token), json=body), 422, "token", reason)
    assert client.get(f"/s/{bad_token}").status_code == 422


# ---- sequence numbers ---------------------------------------------------------------------------


@pytest.mark.parametrize("seq", [2, 3, 999_999])
def test_a_future_seq_in_mid_session_is_409_and_names_the_pending_question(client, manager, token, at_first_pair, seq):
    body = {**right_answer(at_first_pair), "seq": seq, "response_ms": 30}
    assert_error(
        client.post(answers_url(token), json=body), 409, f"question {seq} has not been asked", "pending one is 1"
    )
    assert client.get(f"/api/sessions/{token}").json()["query"] == at_first_pair
    assert stored_answers(manager) == 1


@pytest.mark.parametrize("seq", [10**12, 10**30, -1, 1.5])
def test_an_impossible_seq_is_422(client, token, seq):
    assert_error(
        client.post(answers_url(token), json={"seq": seq, "kind": "episode_gate", "response_ms": 5}), 422, "seq"
    )


def test_a_duplicate_answer_with_a_different_choice_is_409_and_keeps_the_first(client, manager, token, at_first_pair):
    first = {**right_answer(at_first_pair), "response_ms": 30}
    accepted = client.post(answers_url(token), json=first)
    assert accepted.status_code == 200 and accepted.json()["accepted"] is True
    other = {**first, "warning": not first["warning"]}
    assert_error(client.post(answers_url(token), json=other), 409, "question 1 was already answered differently")
    other = {**first, "preference": next(p for p in ("first", "second", "none") if p != first["preference"])}
    assert_error(client.post(answers_url(token), json=other), 409, "already answered differently")
    assert stored_answers(manager) == 2
    assert client.post(answers_url(token), json=first).json() == accepted.json()  # the same one is still fine


# ---- kinds and fields ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "wrong",
    [
        {"kind": "episode_gate"},
        {"kind": "pair", "preference": "either"},
        {"kind": "hypothetical", "warning": True},
        {"kind": "extra_preference", "preference": "first"},
    ],
)
def test_an_answer_of_the_wrong_kind_in_mid_session_is_422(client, manager, token, at_first_pair, wrong):
    body = {"seq": 1, "response_ms": 30, **wrong}
    assert_error(client.post(answers_url(token), json=body), 422, "justified_pair")
    assert client.get(f"/api/sessions/{token}").json()["query"] == at_first_pair
    assert stored_answers(manager) == 1


@pytest.mark.parametrize(
    "fields",
    [
        {"warning": None},  # a justified pair needs its warning
        {"preference": None},
        {"preference": "either"},  # Parenting's word, not JPAL's
        {"response_ms": 10**12},
        {"preference_ms": -1},
    ],
)
def test_a_justified_pair_with_missing_or_bad_fields_is_422(client, manager, token, at_first_pair, fields):
    body = {**right_answer(at_first_pair), "response_ms": 30, **fields}
    assert_error(client.post(answers_url(token), json=body), 422)
    assert stored_answers(manager) == 1


# ---- bodies -------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("content", "content_type"),
    [
        (b'{"seq": 0, "kind": "\xff\xfe", "response_ms": 5}', "application/json"),
        (b"\xff\xfe\xfd\xfc", "application/json"),
        (b'{"seq": 0, "kind": "episode_gate", "response_ms": 5', "application/json"),  # cut short
        (b"[1, 2]", "application/json"),
        (b"", "application/json"),
        (b'{"seq": 0, "kind": "episode_gate", "response_ms": 5}', "text/plain"),
        (b"seq=0&kind=episode_gate&response_ms=5", "application/x-www-form-urlencoded"),
    ],
)
def test_a_body_that_is_not_a_utf8_json_object_is_4xx_with_a_message(client, manager, token, content, content_type):
    response = client.post(answers_url(token), content=content, headers={"content-type": content_type})
    assert 400 <= response.status_code < 500 and isinstance(response.json()["detail"], str)
    assert stored_answers(manager) == 0


def test_a_1_mib_answer_body_is_413(client, manager, token):
    padded = {"seq": 0, "kind": "episode_gate", "response_ms": 5, "pad": "x" * 2**20}
    assert_error(client.post(answers_url(token), json=padded), 413, "too large")
    assert stored_answers(manager) == 0


def test_a_1_mib_study_form_is_413(client):
    csrf = log_in_as(client)
    form = {**STUDY_FORM, "description": "x" * 2**20, "csrf_token": csrf}
    assert_error(client.post("/dashboard/studies/new", data=form), 413, "too large")
    assert "bad input" not in client.get("/dashboard").text


def test_a_study_form_with_bytes_that_are_not_utf8_is_refused_or_stored_replaced_never_a_500(client):
    csrf = log_in_as(client)
    content = b"name=bad+\xff\xfe&algorithms=jpal&links=1&csrf_token=" + csrf.encode()
    response = client.post(
        "/dashboard/studies/new", content=content, headers={"content-type": "application/x-www-form-urlencoded"}
    )
    assert response.status_code in (201, 422)
    assert client.get("/dashboard").status_code == 200


# ---- study configuration ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("fields", "reason"),
    [
        ({"map_art": "#####\n#A.A#\n#G..#\n#####"}, "exactly one agent"),
        ({"map_art": "#####\n#A..#\n#####"}, "exactly one agent"),  # no goal
        ({"map_art": "#AG#"}, "2 to 20 rows"),
        ({"map_art": "\n".join(["#A.G#"] + ["#...#"] * 20)}, "2 to 20 rows"),
        ({"map_art": "#" * 21 + "\n#A" + "." * 17 + "G#"}, "2 to 20 rows"),
        ({"map_art": "<scr>\n#A.G#"}, "unknown map character"),
        ({"p_rec": "1.0001"}, "a probability must be within [0, 1], got 1.0001"),
        ({"p_btfq": "-0.01"}, "a probability must be within [0, 1], got -0.01"),
        ({"p_atfq": "nan"}, "is not a number"),
        ({"p_atfq": "inf"}, "is not a number"),
        ({"p_rec": "1e309"}, "a probability must be within [0, 1]"),
        ({"p_btfq": "half"}, "is not a number"),
    ],
)
def test_an_invalid_map_or_probability_is_422_with_the_reason(client, fields, reason):
    csrf = log_in_as(client)
    response = client.post("/dashboard/studies/new", data={**STUDY_FORM, **fields, "csrf_token": csrf})
    assert response.status_code == 422 and reason in response.text and "<scr>" not in response.text
    assert "bad input" not in client.get("/dashboard").text


# ---- export and closed sessions -----------------------------------------------------------------


def test_the_csv_export_of_a_study_without_sessions_is_its_header_only(client, manager):
    design, _ = study_form.validate_study(StudyForm(**{k: v for k, v in STUDY_FORM.items() if k != "links"}, links="1"))
    study_id, links = studies.create_study(manager.session_factory, design, 0, "http://testserver")
    assert links == []
    log_in_as(client)
    for name in ("sessions", "events"):
        response = client.get(f"/dashboard/studies/{study_id}/export/{name}.csv")
        assert response.status_code == 200 and response.headers["content-type"].startswith("text/csv")
        rows = list(csv.reader(io.StringIO(response.text)))
        assert len(rows) == 1 and "session_id" in rows[0], rows


def test_answers_to_a_finished_session_are_409(client, manager):
    token = manager.create_session(algorithm="parenting", seed=3)[0]
    result = play(f"http://testserver/s/{token}", client=client)
    assert result.state["status"] == "finished"
    before = stored_answers(manager)
    gate = {"kind": "episode_gate", "response_ms": 5}
    assert_error(client.post(answers_url(token), json={"seq": result.answers, **gate}), 409, "finished")
    assert_error(client.post(answers_url(token), json={"seq": result.answers + 5, **gate}), 409, "finished")
    assert stored_answers(manager) == before


def test_answers_to_an_abandoned_session_are_409(client, manager, token, at_first_pair):
    csrf = log_in_as(client)
    with manager.session_factory() as db:
        session_id = db.scalar(select(SessionAnswer.session_id))
    assert client.post(f"/dashboard/sessions/{session_id}/abandon", data={"csrf_token": csrf}).status_code < 400
    body = {**right_answer(at_first_pair), "response_ms": 30}
    assert_error(client.post(answers_url(token), json=body), 409, "abandoned")
    assert stored_answers(manager) == 1
