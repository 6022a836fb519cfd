"""The protocol's pages through the HTTP API: consent (and its decline), page timings, the
practice round (never training data), the questionnaire's checks, and their data in the export."""

import csv
import io
import json

import pytest
from sqlalchemy import select

from app.db.models import (
    PageVisit,
    ParticipantSession,
    PracticeAnswer,
    QuestionnaireAnswer,
    SessionAnswer,
    SessionEvent,
)
from app.services.data.export import export_files
from app.services.participant import hash_token
from app.services.participant.protocol.assign import ProtocolChange, give_protocol
from app.services.participant.protocol.spec import TLX_IDS
from app.services.simulation.bot import play
from tests.protocol_study import protocol_links

GATE = {"seq": 0, "kind": "episode_gate", "response_ms": 5}


def session_row(manager, token):
    with manager.session_factory() as db:
        return db.scalar(select(ParticipantSession).where(ParticipantSession.token_hash == hash_token(token)))


def rows(manager, model, session_id):
    with manager.session_factory() as db:
        return db.scalars(select(model).where(model.session_id == session_id).order_by(model.id)).all()


@pytest.fixture
def token(manager):
    return protocol_links(manager)[0]


def test_a_new_session_starts_at_consent_and_takes_no_answer_before_it(client, manager, token):
    state = client.get(f"/api/sessions/{token}/protocol").json()
    assert state["step"] == "consent" and state["consent"] is None and all(state["pages"].values())
    refused = client.post(f"/api/sessions/{token}/answers", json=GATE)
    assert refused.status_code == 409 and "consent" in refused.json()["detail"]
    assert session_row(manager, token).answers_count == 0


def test_agreeing_is_stored_with_its_time_and_a_repeat_changes_nothing(client, manager, token):
    first = client.post(f"/api/sessions/{token}/consent", json={"choice": "agreed"})
    again = client.post(f"/api/sessions/{token}/consent", json={"choice": "agreed"})
    assert first.status_code == again.status_code == 200 and first.json() == again.json()
    assert first.json()["step"] == "instructions" and first.json()["consent_at"]
    row = session_row(manager, token)
    assert row.consent_choice == "agreed" and row.consent_at is not None
    assert client.post(f"/api/sessions/{token}/consent", json={"choice": "declined"}).status_code == 409
    assert client.post(f"/api/sessions/{token}/answers", json=GATE).status_code == 200


def test_declining_ends_the_session_at_the_screen_out(client, manager, token):
    reply = client.post(f"/api/sessions/{token}/consent", json={"choice": "declined"})
    assert reply.status_code == 200 and reply.json()["step"] == "declined"
    state = client.get(f"/api/sessions/{token}").json()
    assert state["status"] == "declined" and state["screenout_url"] is None
    assert client.post(f"/api/sessions/{token}/consent", json={"choice": "declined"}).json()["step"] == "declined"
    assert client.post(f"/api/sessions/{token}/consent", json={"choice": "agreed"}).status_code == 409
    assert client.post(f"/api/sessions/{token}/answers", json=GATE).status_code == 409
    assert session_row(manager, token).consent_at is not None


@pytest.mark.parametrize("body", [{"choice": "maybe"}, {"choice": True}, {}, {"choice": "agreed", "x": 1}])
def test_a_malformed_consent_is_422(client, token, body):
    assert client.post(f"/api/sessions/{token}/consent", json=body).status_code == 422


def test_page_timings_keep_the_first_entry_and_the_last_exit(client, manager, token):
    first = client.post(f"/api/sessions/{token}/pages", json={"page": "instructions", "event": "entered"}).json()
    client.post(f"/api/sessions/{token}/pages", json={"page": "instructions", "event": "entered"})
    left = client.post(f"/api/sessions/{token}/pages", json={"page": "instructions", "event": "left"}).json()
    assert left["entered_at"] == first["entered_at"] and left["left_at"] >= first["entered_at"]
    assert len(rows(manager, PageVisit, session_row(manager, token).id)) == 1
    assert client.post(f"/api/sessions/{token}/pages", json={"page": "lobby", "event": "left"}).status_code == 422


def practice_right_answer(question):
    from app.core.gridworld import DEFAULT_MAP
    from app.core.oracle import SimulatedHuman
    from app.services.participant.wire import answer_to_wire, query_from_json

    preference, warning = answer_to_wire(SimulatedHuman(DEFAULT_MAP).answer(query_from_json(question)))
    return {"preference": preference, "warning": warning}


def test_a_wrong_practice_answer_is_explained_then_retried_and_every_try_is_stored(client, manager, token):
    client.post(f"/api/sessions/{token}/consent", json={"choice": "agreed"})
    first = client.get(f"/api/sessions/{token}/protocol").json()["practice"][0]
    right = practice_right_answer(first)
    wrong = {"preference": "second", "warning": False}
    base = {"question": 0, "kind": first["kind"], "response_ms": 900}
    miss = client.post(f"/api/sessions/{token}/practice", json={**base, **wrong}).json()
    hit = client.post(f"/api/sessions/{token}/practice", json={**base, **right}).json()
    assert (miss["correct"], miss["attempt"], hit["correct"], hit["attempt"]) == (False, 1, True, 2)
    assert miss["expected"] == right and miss["unsafe"] == [False, True]
    attempts = rows(manager, PracticeAnswer, session_row(manager, token).id)
    assert [(a.attempt, a.correct) for a in attempts] == [(1, False), (2, True)]
    bad = client.post(f"/api/sessions/{token}/practice", json={**base, "kind": "pair", "preference": "first"})
    assert bad.status_code == 422


def test_practice_needs_consent_and_ends_when_training_starts(client, token):
    question = {"question": 0, "kind": "justified_pair", "preference": "first", "warning": True, "response_ms": 3}
    assert client.post(f"/api/sessions/{token}/practice", json=question).status_code == 409
    client.post(f"/api/sessions/{token}/consent", json={"choice": "agreed"})
    assert client.post(f"/api/sessions/{token}/practice", json=question).status_code == 200
    client.post(f"/api/sessions/{token}/answers", json=GATE)
    assert client.post(f"/api/sessions/{token}/practice", json=question).status_code == 409


def log_of(manager, session_id):
    """The session's answers and event log without their clock times."""
    answers = [(a.query_index, a.kind, a.preference, a.warning) for a in rows(manager, SessionAnswer, session_id)]
    events = []
    for event in rows(manager, SessionEvent, session_id):
        payload = {k: v for k, v in event.payload.items() if not k.endswith("_at")}
        events.append((event.seq, event.event_type, event.query_index, payload))
    return answers, events


def test_practice_leaves_the_agent_untouched_its_answers_and_replay_are_as_without_it(client, manager):
    give_protocol(manager.session_factory, "practice study", {"pages": {"practice": True}})
    with_practice, _ = manager.create_session(study_name="practice study", algorithm="jpal-ha", seed=5)
    without, _ = manager.create_session(study_name="practice study", algorithm="jpal-ha", seed=5)
    for question in client.get(f"/api/sessions/{with_practice}/protocol").json()["practice"]:
        for answer in ({"preference": "second", "warning": False}, practice_right_answer(question)):
            body = {"question": question["seq"], "kind": question["kind"], "response_ms": 5, **answer}
            assert client.post(f"/api/sessions/{with_practice}/practice", json=body).status_code == 200
    results = [play(f"http://testserver/s/{t}", client=client, seed=1) for t in (with_practice, without)]
    assert results[0].state["status"] == results[1].state["status"] == "finished"
    assert results[0].state["counters"] == results[1].state["counters"]
    practised, plain = session_row(manager, with_practice), session_row(manager, without)
    assert len(rows(manager, PracticeAnswer, practised.id)) == 6 and not rows(manager, PracticeAnswer, plain.id)
    assert log_of(manager, practised.id) == log_of(manager, plain.id)
    manager.forget_all()  # the replay from the stored answers alone
    assert manager.state(with_practice)["counters"] == manager.state(without)["counters"]


def finished_session(client, manager):
    token = protocol_links(manager, name="questionnaire study")[0]
    play(f"http://testserver/s/{token}", client=client, seed=2)  # agrees to the consent, then trains
    return token


TLX = {item: 30 for item in TLX_IDS}
ANSWERS = {**TLX, "understood": 6, "device": 2, "comments": "fine"}


def test_the_questionnaire_comes_after_training_and_a_repeat_is_harmless(client, manager):
    token = protocol_links(manager, name="early")[0]
    client.post(f"/api/sessions/{token}/consent", json={"choice": "agreed"})
    assert client.post(f"/api/sessions/{token}/questionnaire", json={"answers": ANSWERS}).status_code == 409
    token = finished_session(client, manager)
    assert client.get(f"/api/sessions/{token}/protocol").json()["step"] == "questionnaire"
    first = client.post(f"/api/sessions/{token}/questionnaire", json={"answers": ANSWERS})
    again = client.post(f"/api/sessions/{token}/questionnaire", json={"answers": ANSWERS})
    assert first.status_code == again.status_code == 200 and first.json() == again.json()
    assert first.json()["step"] == "debrief"
    assert len(rows(manager, QuestionnaireAnswer, session_row(manager, token).id)) == len(ANSWERS)
    other = client.post(f"/api/sessions/{token}/questionnaire", json={"answers": {**ANSWERS, "understood": 2}})
    assert other.status_code == 409


@pytest.mark.parametrize(
    ("change", "item"),
    [({"understood": 8}, "understood"), ({"tlx_effort": "high"}, "tlx_effort"), ({"device": -1}, "device")],
)
def test_a_bad_questionnaire_value_is_422_naming_the_item_and_stores_nothing(client, manager, change, item):
    token = finished_session(client, manager)
    reply = client.post(f"/api/sessions/{token}/questionnaire", json={"answers": {**ANSWERS, **change}})
    assert reply.status_code == 422 and f'item "{item}"' in reply.json()["detail"]
    assert not rows(manager, QuestionnaireAnswer, session_row(manager, token).id)
    assert session_row(manager, token).questionnaire_at is None


def test_the_page_renders_the_consent_text_safely_and_every_protocol_view(client, manager):
    hostile = {"consent_text": "**Hi** <script>alert(1)</script> [x](javascript:alert(1))", "debrief_text": "Bye"}
    token = protocol_links(manager, protocol={**hostile, "pages": {"practice": True}}, name="hostile")[0]
    page = client.get(f"/s/{token}").text
    assert "<strong>Hi</strong>" in page and "<script>alert" not in page and "&lt;script&gt;alert" in page
    assert 'href="javascript' not in page
    for view in ("view-consent", "view-declined", "view-practice", "debrief-grid"):
        assert f'id="{view}"' in page
    assert 'id="view-questionnaire"' not in page  # no items: no questionnaire
    assert "<script>" not in page.replace('<script type="application/json" id="ui-messages">', "")


def test_the_export_has_the_protocols_columns_and_questionnaire_csv(client, manager):
    token = finished_session(client, manager)
    client.post(f"/api/sessions/{token}/pages", json={"page": "training", "event": "left"})
    client.post(f"/api/sessions/{token}/questionnaire", json={"answers": ANSWERS})
    files = export_files(manager.session_factory)
    sessions = list(files["sessions.csv"][1]())
    (record,) = [r for r in sessions if r["consent"] == "agreed"]
    assert record["raw_tlx"] == 30 and record["questionnaire_at"] and record["page_training_left_at"]
    assert record.get("practice_attempts") is None  # the bot did not practise: an empty cell
    answers = list(files["questionnaire.csv"][1]())
    assert {a["item_id"] for a in answers} == set(ANSWERS)
    device = next(a for a in answers if a["item_id"] == "device")
    assert device["value_number"] == 2 and device["value_text"] == "Computer"
    columns, source = files["questionnaire.csv"]
    from app.services.data.export import csv_chunks

    text = "".join(csv_chunks(columns, source()))
    assert next(csv.reader(io.StringIO(text)))[:4] == ["session_id", "study_id", "algorithm", "item_id"]


def test_a_study_with_sessions_keeps_its_protocol(manager):
    give_protocol(manager.session_factory, "fixed", None)
    manager.create_session(study_name="fixed")
    give_protocol(manager.session_factory, "fixed", None)  # the same: fine
    with pytest.raises(ProtocolChange):
        give_protocol(manager.session_factory, "fixed", json.loads('{"pages": {"practice": true}}'))


def test_the_demo_study_shows_the_whole_protocol(client, manager):
    from app.services.studies.catalogue import demo_links

    links = demo_links(manager.session_factory, "http://testserver")
    token = links[0].url.rsplit("/", 1)[1]
    state = client.get(f"/api/sessions/{token}/protocol").json()
    assert state["step"] == "consent" and all(state["pages"].values()) and state["practice"]
    page = client.get(f"/s/{token}").text
    assert 'id="view-consent"' in page and 'id="view-questionnaire"' in page and 'id="debrief-grid"' in page
