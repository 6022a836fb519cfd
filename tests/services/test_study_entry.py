"""The study entry link: assignment, recruitment ids, resume, quota and state, completion and
screen-out templates, seed policies and idle sessions (app.services.studies.entry and friends)."""

from __future__ import annotations

import json
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from datetime import timedelta
from urllib.parse import parse_qsl, urlsplit

import pytest
from sqlalchemy import select, update

from app.db.models import ParticipantSession, SessionAccessToken, Study, utc_now
from app.errors import NotFound
from app.services.data.export import session_records
from app.services.participant import AnswerSubmission, SessionClosed
from app.services.participant.protocol import steps as protocol_steps
from app.services.studies import entry as study_entry
from app.services.studies import entry_guard, monitor
from app.services.studies.catalogue import create_study
from app.services.studies.completion import parse_redirect_template, render_redirect
from app.services.studies.entry import EntryNotFound, join
from app.services.studies.form import StudyForm, StudyValidationError, validate_study
from app.services.studies.recruitment import clean_value, recruitment_of

BASE = "http://lab.example"
ALGORITHMS = ["parenting", "jpal", "jpal-ha"]


@pytest.fixture
def factory(manager):
    return manager.session_factory


def make_study(factory, **fields) -> Study:
    form = StudyForm(name=fields.pop("name", "entry study"), links="1", **fields)
    design, _ = validate_study(form)
    study_id, _links = create_study(factory, design, 1, BASE)
    with factory() as db, db.begin():
        # the one link create_study insists on is not an arrival: start from an empty study
        for row in db.scalars(select(ParticipantSession).where(ParticipantSession.study_id == study_id)):
            db.delete(row)
        study = db.get(Study, study_id)
        db.expunge(study)
    return study


def rows(factory, study_id: int) -> list[ParticipantSession]:
    with factory() as db:
        # in arrival order: without ORDER BY, PostgreSQL returns a table's rows in whatever order
        # its heap holds them, which an UPDATE can change (the seed-list test failed so once)
        query = (
            select(ParticipantSession).where(ParticipantSession.study_id == study_id).order_by(ParticipantSession.id)
        )
        found = list(db.scalars(query))
        db.expunge_all()
    return found


def session_of(factory, token: str) -> ParticipantSession:
    from app.db import sessions as stored

    with factory() as db:
        found = stored.session_by_token_hash(db, study_entry.hash_token(token))
        assert found is not None
        db.expunge(found)
    return found


def answer_gate(manager, token: str) -> None:
    state = manager.state(token)
    query = state["query"]
    manager.submit(token, AnswerSubmission(seq=query["seq"], kind="episode_gate", response_ms=10))


# ---- the key ----------------------------------------------------------------------------------


def test_every_study_has_its_own_key_and_a_bad_key_is_not_found(factory):
    first, second = make_study(factory, name="a"), make_study(factory, name="b")
    assert first.entry_key != second.entry_key and len(first.entry_key) >= 22
    with pytest.raises(EntryNotFound):
        join(factory, "x" * 22, {})
    with pytest.raises(EntryNotFound):
        join(factory, "<script>", {})  # not even looked up


# ---- assignment -------------------------------------------------------------------------------


def test_arrivals_are_balanced_across_the_algorithms(factory):
    study = make_study(factory, algorithms=ALGORITHMS)
    for _ in range(7):
        assert join(factory, study.entry_key, {}).created
    counts = sorted(Counter(r.algorithm for r in rows(factory, study.id)).values())
    assert counts == [2, 2, 3]


def test_unfinished_sessions_free_their_place_when_they_do_not_count(factory, manager):
    counting = make_study(factory, name="counting", algorithms=["jpal", "jpal-ha"])
    freeing = make_study(factory, name="freeing", algorithms=["jpal", "jpal-ha"], count_inactive="")
    for study in (counting, freeing):
        join(factory, study.entry_key, {})  # jpal
        second = join(factory, study.entry_key, {})  # jpal-ha, then abandoned
        monitor.abandon(factory, session_of(factory, second.token).id)
        join(factory, study.entry_key, {})
    assert Counter(r.algorithm for r in rows(factory, counting.id)) == {"jpal": 2, "jpal-ha": 1}
    # the freeing study's third arrival replaced the abandoned jpal-ha session
    assert Counter(r.algorithm for r in rows(factory, freeing.id)) == {"jpal": 1, "jpal-ha": 2}


def test_concurrent_arrivals_never_exceed_the_quota_and_stay_balanced(factory):
    study = make_study(factory, algorithms=ALGORITHMS, max_participants="9")
    with ThreadPoolExecutor(8) as pool:
        arrivals = list(pool.map(lambda i: join(factory, study.entry_key, {"participant": f"p{i}"}), range(24)))
    assert sum(a.created for a in arrivals) == 9
    assert Counter(a.reason for a in arrivals if not a.created) == {"full": 15}
    assert sorted(Counter(r.algorithm for r in rows(factory, study.id)).values()) == [3, 3, 3]


# ---- recruitment ids and resume ---------------------------------------------------------------


PROLIFIC = {"PROLIFIC_PID": "5f1e-pid", "STUDY_ID": "st-1", "SESSION_ID": "se-1", "utm_source": "x"}
CONSENT_PROTOCOL = json.dumps(
    {
        "pages": {"consent": True, "instructions": True, "practice": True, "questionnaire": True, "debrief": True},
        "consent_text": "Agree?",
        "debrief_text": "Thanks",
        "questionnaire": [{"type": "likert", "id": "ease", "text": "Easy?", "points": 5, "low": "No", "high": "Yes"}],
    }
)


def test_the_platform_id_is_stored_and_the_same_id_resumes_its_session(factory, manager):
    study = make_study(factory)
    first = join(factory, study.entry_key, PROLIFIC)
    answer_gate(manager, first.token)
    pending = manager.state(first.token)["query"]
    again = join(factory, study.entry_key, PROLIFIC)
    assert not again.created and again.token != first.token
    (row,) = rows(factory, study.id)
    assert (row.platform, row.platform_id) == ("prolific", "5f1e-pid")
    assert row.url_params == {"PROLIFIC_PID": "5f1e-pid", "STUDY_ID": "st-1", "SESSION_ID": "se-1"}
    assert manager.state(again.token)["query"] == pending  # the same question, nothing lost
    assert manager.state(first.token)["query"] == pending  # the first tab still works


def test_each_platform_is_recognised_in_order(factory):
    assert recruitment_of({"workerId": "W1", "assignmentId": "A", "hitId": "H"}).platform == "mturk"
    assert recruitment_of({"survey_code": "123"}).platform == "sona"
    assert recruitment_of({"participant": "7"}).platform == "participant"
    assert recruitment_of({"participant": "7", "PROLIFIC_PID": "p"}).platform == "prolific"
    assert recruitment_of({"STUDY_ID": "only"}).platform is None


def test_re_arrivals_never_retire_another_tabs_token(factory, manager):
    study = make_study(factory, resume_policy="id")
    first = join(factory, study.entry_key, {"participant": "same"})
    answer_gate(manager, first.token)
    again = [join(factory, study.entry_key, {"participant": "same"}) for _ in range(entry_guard.MAX_ARRIVAL_TOKENS)]
    assert {a.kind for a in again} == {"session"}
    assert manager.state(first.token)["questions_answered"] == 0  # the first tab still works
    assert all(manager.state(a.token)["query"] == manager.state(first.token)["query"] for a in again)
    # past the bound a re-arrival gets no further token (none is retired): the researcher can issue one
    assert join(factory, study.entry_key, {"participant": "same"}).kind == "elsewhere"
    with factory() as db:
        assert len(db.scalars(select(SessionAccessToken)).all()) == entry_guard.MAX_ARRIVAL_TOKENS


def test_the_cookie_resumes_a_session_without_an_id(factory):
    study = make_study(factory)
    first = join(factory, study.entry_key, {})
    assert join(factory, study.entry_key, {}, cookie_token=first.token).token == first.token
    other = make_study(factory, name="other")
    assert join(factory, other.entry_key, {}, cookie_token=first.token).created  # another study's cookie


def test_a_finished_session_sees_already_completed_with_its_code(factory):
    study = make_study(factory, completion_redirect_url="https://done.example/?pid={PROLIFIC_PID}")
    first = join(factory, study.entry_key, PROLIFIC)
    with factory() as db, db.begin():
        db.execute(update(ParticipantSession).values(status="finished"))
    again = join(factory, study.entry_key, PROLIFIC)
    code = session_of(factory, first.token).completion_code
    assert (again.kind, again.completion_code) == ("completed", code)
    assert dict(parse_qsl(urlsplit(again.redirect_url).query)) == {"pid": "5f1e-pid", "cc": code}


def test_hostile_ids_are_cleaned_cut_and_kept_as_typed_otherwise(factory):
    hostile = "<b>x</b>\x00\n\u202e" + "y" * 500
    assert clean_value(hostile) == ("<b>x</b>" + "y" * 500)[:200]
    study = make_study(factory)
    join(factory, study.entry_key, {"PROLIFIC_PID": hostile})
    assert join(factory, study.entry_key, {"PROLIFIC_PID": hostile}).created is False  # the same cleaned id
    (row,) = rows(factory, study.id)
    assert row.platform_id == clean_value(hostile) and len(row.platform_id) == 200
    assert join(factory, study.entry_key, {"PROLIFIC_PID": "\x00\x01 "}).created  # empty once cleaned: no id
    assert rows(factory, study.id)[-1].platform is None


# ---- who can resume a session (issue 26) -------------------------------------------------------


def test_a_stranger_with_only_the_pid_gets_no_session_access_and_no_code(factory, manager):
    study = make_study(factory, completion_code_mode="fixed", fixed_completion_code="PAID1")
    victim = join(factory, study.entry_key, PROLIFIC)
    answer_gate(manager, victim.token)
    pid_only = {"PROLIFIC_PID": PROLIFIC["PROLIFIC_PID"]}
    wrong_session = {**PROLIFIC, "SESSION_ID": "guessed"}
    for query in (pid_only, wrong_session):
        stranger = join(factory, study.entry_key, query)  # no cookie: another browser
        assert (stranger.kind, stranger.token, stranger.completion_code) == ("elsewhere", None, None)
    with factory() as db:
        assert db.scalars(select(SessionAccessToken)).all() == []  # nothing was handed out
    with factory() as db, db.begin():
        db.execute(update(ParticipantSession).values(status="finished"))
    finished = join(factory, study.entry_key, pid_only)
    assert (finished.kind, finished.completion_code, finished.redirect_url) == ("elsewhere", None, None)


def test_the_same_pid_with_the_matching_session_id_resumes_in_a_new_browser(factory, manager):
    study = make_study(factory)
    first = join(factory, study.entry_key, PROLIFIC)
    answer_gate(manager, first.token)
    pending = manager.state(first.token)["query"]
    new_browser = join(factory, study.entry_key, PROLIFIC)
    assert new_browser.kind == "session" and new_browser.token != first.token
    assert manager.state(new_browser.token)["query"] == pending
    mturk = {"workerId": "W1", "assignmentId": "A1", "hitId": "H"}
    assert join(factory, study.entry_key, mturk).created
    assert join(factory, study.entry_key, mturk).kind == "session"
    assert join(factory, study.entry_key, {**mturk, "assignmentId": "A2"}).kind == "elsewhere"


@pytest.mark.parametrize("query", [{"participant": "17"}, {"survey_code": "4711"}])
def test_sign_up_sheet_and_sona_ids_resume_only_in_their_own_browser(factory, query):
    study = make_study(factory)
    first = join(factory, study.entry_key, query)
    assert join(factory, study.entry_key, query).kind == "elsewhere"  # counting through the sheet
    assert join(factory, study.entry_key, query, cookie_token=first.token).token == first.token
    assert join(factory, study.entry_key, {}, cookie_token=first.token).token == first.token


def test_the_browser_policy_resumes_only_in_the_sessions_own_browser(factory):
    study = make_study(factory, resume_policy="browser")
    first = join(factory, study.entry_key, PROLIFIC)
    assert join(factory, study.entry_key, PROLIFIC).kind == "elsewhere"  # even with the matching value
    assert join(factory, study.entry_key, PROLIFIC, cookie_token=first.token).token == first.token


def test_the_experimenter_issues_a_new_access_link_that_resumes_the_session(factory, manager):
    study = make_study(factory, resume_policy="browser")
    first = join(factory, study.entry_key, PROLIFIC)
    answer_gate(manager, first.token)
    link = study_entry.issue_access_link(factory, session_of(factory, first.token).id, BASE)
    token = link.rsplit("/s/", 1)[1]
    assert link.startswith(f"{BASE}/s/") and token != first.token
    assert manager.state(token)["query"] == manager.state(first.token)["query"]
    with pytest.raises(NotFound):
        study_entry.issue_access_link(factory, 10**9, BASE)


# ---- bounded creation (issue 26) -----------------------------------------------------------------


def test_one_client_with_200_new_ids_creates_at_most_the_limit_and_another_client_gets_in(factory):
    study = make_study(factory)
    arrivals = [join(factory, study.entry_key, {"PROLIFIC_PID": f"f{i}"}, client="198.51.100.7") for i in range(200)]
    assert sum(a.created for a in arrivals) == entry_guard.DEFAULT_RATE_LIMIT
    refused = [a for a in arrivals if not a.created]
    assert {a.kind for a in refused} == {"busy"} and all(0 < a.retry_after <= 600 for a in refused)
    assert join(factory, study.entry_key, {"PROLIFIC_PID": "real"}, client="203.0.113.9").created
    assert len(rows(factory, study.id)) == entry_guard.DEFAULT_RATE_LIMIT + 1


def test_the_rate_is_per_study_configurable_and_frees_up_after_its_window(factory):
    study = make_study(factory, entry_rate_limit="3")
    assert [join(factory, study.entry_key, {}, client="a").created for _ in range(4)] == [True] * 3 + [False]
    from app.db.models import EntryCreation

    with factory() as db, db.begin():
        db.execute(update(EntryCreation).values(created_at=utc_now() - timedelta(seconds=601)))
    assert join(factory, study.entry_key, {}, client="a").created
    unlimited = make_study(factory, name="lab room", entry_rate_limit="none")
    assert all(join(factory, unlimited.entry_key, {}, client="a").created for _ in range(30))


def test_a_study_can_require_a_recruitment_id(factory):
    study = make_study(factory, require_recruitment_id="on")
    assert join(factory, study.entry_key, {}).kind == "no_id"
    assert join(factory, study.entry_key, {"STUDY_ID": "only"}).kind == "no_id"
    assert join(factory, study.entry_key, {"participant": "1"}).created
    assert rows(factory, study.id)[0].platform_id == "1" and len(rows(factory, study.id)) == 1


def age(factory, study_id: int, minutes: int) -> None:
    with factory() as db, db.begin():
        db.execute(
            update(ParticipantSession)
            .where(ParticipantSession.study_id == study_id)
            .values(created_at=utc_now() - timedelta(minutes=minutes))
        )


def test_a_session_not_started_by_the_deadline_stops_counting_toward_the_quota(factory, manager):
    study = make_study(factory, max_participants="2", start_deadline_min="5", protocol=CONSENT_PROTOCOL)
    unused = join(factory, study.entry_key, {})
    consented = join(factory, study.entry_key, {})
    protocol_steps.give_consent(factory, consented.token, "agreed")
    assert join(factory, study.entry_key, {}).reason == "full"
    age(factory, study.id, 4)
    assert join(factory, study.entry_key, {}).reason == "full"  # not yet
    age(factory, study.id, 6)
    late = join(factory, study.entry_key, {})
    assert late.created  # the unused arrival's place; the consented one still counts
    assert join(factory, study.entry_key, {}).reason == "full"
    assert manager.state(unused.token)["status"] == "created"  # it still works if its participant comes


# ---- every protocol page resumes where the session is (issue 26) --------------------------------


def test_a_re_arrival_lands_on_each_protocol_page_and_completed_only_after_the_questionnaire(factory, manager):
    study = make_study(factory, protocol=CONSENT_PROTOCOL, algorithms=["jpal"])
    first = join(factory, study.entry_key, PROLIFIC)

    def arrive_again() -> str:
        for cookie in (first.token, None):  # the same browser, and a new one with SESSION_ID
            again = join(factory, study.entry_key, PROLIFIC, cookie_token=cookie)
            assert again.kind == "session", again
        return protocol_steps.protocol_state(factory, again.token)["step"]

    assert arrive_again() == "consent"
    protocol_steps.give_consent(factory, first.token, "agreed")
    assert arrive_again() == "instructions"
    protocol_steps.record_visit(factory, first.token, "instructions", "left")
    assert arrive_again() == "practice"
    protocol_steps.record_visit(factory, first.token, "practice", "left")
    assert arrive_again() == "training"
    answer_gate(manager, first.token)
    assert arrive_again() == "training"
    with factory() as db, db.begin():
        db.execute(update(ParticipantSession).values(status="finished"))
    assert arrive_again() == "questionnaire"  # not "already completed": the questionnaire is due
    protocol_steps.submit_questionnaire(factory, first.token, {"ease": 4})
    done = join(factory, study.entry_key, PROLIFIC)
    assert done.kind == "completed" and done.completion_code == session_of(factory, first.token).completion_code


# ---- quota and state --------------------------------------------------------------------------


def test_a_full_paused_or_closed_study_makes_no_session_and_offers_the_screenout(factory):
    study = make_study(
        factory, max_participants="1", screenout_redirect_url="https://p.example/so?x=1", screenout_code="SO1"
    )
    assert join(factory, study.entry_key, {}).created
    full = join(factory, study.entry_key, {"PROLIFIC_PID": "late"})
    assert (full.kind, full.reason) == ("unavailable", "full")
    assert dict(parse_qsl(urlsplit(full.redirect_url).query)) == {"x": "1", "cc": "SO1"}
    for state in ("paused", "closed"):
        study_entry.set_entry_state(factory, study.id, state)
        assert join(factory, study.entry_key, {}).reason == state
    study_entry.set_entry_state(factory, study.id, "open")
    assert join(factory, study.entry_key, {}).reason == "full"
    assert len(rows(factory, study.id)) == 1
    with pytest.raises(ValueError, match="one of open, paused, closed"):
        study_entry.set_entry_state(factory, study.id, "gone")


# ---- completion codes and redirect templates --------------------------------------------------


def test_redirect_templates_are_filled_url_encoded_and_merged():
    params = {"PROLIFIC_PID": "a b&c", "STUDY_ID": "s/1"}
    url = render_redirect("https://x.example/p/{STUDY_ID}?cc=OLD&cc=AGAIN&pid={PROLIFIC_PID}", "K-1", params)
    assert url == "https://x.example/p/s%2F1?cc=K-1&pid=a+b%26c"
    placed = render_redirect("https://x.example/?code={code}&s={SESSION_ID}", "K-1", params)
    assert placed == "https://x.example/?code=K-1&s="
    assert render_redirect("https://x.example/", None, {}) == "https://x.example/"


@pytest.mark.parametrize(
    ("template", "reason"),
    [
        ("https://x.example/?u={user}", "unknown placeholder"),
        ("https://x.example/?u={code", "brace"),
        ("ftp://x.example/", "http"),
        ("https://{code}.example/", "http"),
        ("https://x.example/ a", "no spaces"),
    ],
)
def test_bad_templates_are_refused(template, reason):
    with pytest.raises(ValueError, match=reason):
        parse_redirect_template(template)


def test_a_fixed_completion_code_is_every_sessions_code(factory):
    study = make_study(factory, completion_code_mode="fixed", fixed_completion_code="C1A2B3")
    for _ in range(3):
        join(factory, study.entry_key, {})
    assert {r.completion_code for r in rows(factory, study.id)} == {"C1A2B3"}
    random_codes = make_study(factory, name="random")
    for _ in range(3):
        join(factory, random_codes.entry_key, {})
    assert len({r.completion_code for r in rows(factory, random_codes.id)}) == 3


@pytest.mark.parametrize(
    ("fields", "field"),
    [
        ({"max_participants": "0"}, "max_participants"),
        ({"max_participants": "many"}, "max_participants"),
        ({"completion_code_mode": "fixed"}, "fixed_completion_code"),
        ({"completion_code_mode": "sometimes"}, "completion_code_mode"),
        ({"fixed_completion_code": "a b"}, "fixed_completion_code"),
        ({"screenout_code": "x" * 33}, "screenout_code"),
        ({"screenout_redirect_url": "javascript:alert(1)"}, "screenout_redirect_url"),
        ({"seed_policy": "fixed", "seeds": "1 2"}, "seeds"),
        ({"seed_policy": "list", "seeds": "1, x"}, "seeds"),
        ({"seed_policy": "random", "seeds": "4"}, "seeds"),
        ({"seed_policy": "other"}, "seeds"),
        ({"seed_policy": "fixed", "seeds": "-1"}, "seeds"),
        ({"idle_limit_min": "0"}, "idle_limit_min"),
        ({"idle_limit_min": "1441"}, "idle_limit_min"),
        ({"count_inactive": "maybe"}, "count_inactive"),
    ],
)
def test_bad_entry_fields_are_refused_with_their_reason(fields, field):
    with pytest.raises(StudyValidationError) as error:
        validate_study(StudyForm(name="s", **fields))
    assert field in error.value.errors


# ---- seeds ------------------------------------------------------------------------------------


def test_a_fixed_seed_and_a_seed_list_in_order_per_algorithm_wrapping(factory):
    fixed = make_study(factory, name="fixed", algorithms=["jpal", "jpal-ha"], seed_policy="fixed", seeds="77")
    listed = make_study(factory, name="list", algorithms=["jpal", "jpal-ha"], seed_policy="list", seeds="5, 6")
    for _ in range(6):
        join(factory, fixed.entry_key, {})
        join(factory, listed.entry_key, {})
    assert {r.seed for r in rows(factory, fixed.id)} == {77}
    by_algorithm = {a: [r.seed for r in rows(factory, listed.id) if r.algorithm == a] for a in ("jpal", "jpal-ha")}
    assert by_algorithm == {"jpal": [5, 6, 5], "jpal-ha": [5, 6, 5]}


# ---- idle sessions ----------------------------------------------------------------------------


def idle_for(factory, study_id: int, minutes: int) -> None:
    with factory() as db, db.begin():
        db.execute(
            update(ParticipantSession)
            .where(ParticipantSession.study_id == study_id)
            .values(last_activity_at=utc_now() - timedelta(minutes=minutes))
        )


def test_an_idle_session_times_out_on_read_keeps_its_answers_and_refuses_more(factory, manager):
    study = make_study(
        factory, idle_limit_min="5", screenout_redirect_url="https://p.example/so?c={code}", screenout_code="TO"
    )
    arrival = join(factory, study.entry_key, PROLIFIC)
    answer_gate(manager, arrival.token)
    idle_for(factory, study.id, 4)
    assert manager.state(arrival.token)["status"] == "running"  # not yet
    idle_for(factory, study.id, 6)
    state = manager.state(arrival.token)
    assert state["status"] == "timed_out" and state["questions_answered"] == 0
    assert session_of(factory, arrival.token).answers_count == 1  # kept
    with pytest.raises(SessionClosed, match="timed out after 5 minutes"):
        manager.submit(
            arrival.token,
            AnswerSubmission(seq=1, kind="justified_pair", preference="first", warning=False, response_ms=5),
        )
    from app.services.studies.catalogue import screenout_url

    assert screenout_url(factory, arrival.token, state) == "https://p.example/so?c=TO"


def test_the_monitor_and_the_export_bring_idle_sessions_up_to_date(factory):
    study = make_study(factory, idle_limit_min="1")
    join(factory, study.entry_key, {"participant": "<i>p</i>"})
    idle_for(factory, study.id, 2)
    (row,) = monitor.snapshot(factory, study.id)["sessions"]
    assert (row["status"], row["platform"], row["platform_id"]) == ("timed_out", "participant", "<i>p</i>")
    study2 = make_study(factory, name="export", idle_limit_min="1")
    join(factory, study2.entry_key, {})
    idle_for(factory, study2.id, 2)
    (record,) = list(session_records(factory, study2.id))
    assert (record["status"], record["idle_limit_s"]) == ("timed_out", 60)


def test_a_timed_out_session_frees_its_place_when_unfinished_ones_do_not_count(factory):
    study = make_study(factory, max_participants="1", count_inactive="", idle_limit_min="1")
    assert join(factory, study.entry_key, {}).created
    assert join(factory, study.entry_key, {}).reason == "full"
    idle_for(factory, study.id, 2)
    assert join(factory, study.entry_key, {}).created
