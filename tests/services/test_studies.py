import csv
import io
from collections import Counter
from urllib.parse import parse_qs, unquote, urlsplit

import pytest
from sqlalchemy import select

from app.core.gridworld import ISLAND_NAVIGATION
from app.db.models import ParticipantSession, SessionEvent, Study
from app.errors import StudyNotFound
from app.services.participant import hash_token, new_agent
from app.services.participant.wire import query_json
from app.services.studies.catalogue import (
    balanced_assignment,
    completion_url,
    create_links,
    create_study,
    links_csv,
    links_csv_data_uri,
    record_url_params,
)
from app.services.studies.form import StudyForm, StudyValidationError, validate_study

BASE = "http://lab.example"
SMALL_MAP = "#####\n#A.G#\n#WWW#\n#####"


@pytest.fixture
def factory(manager):
    return manager.session_factory


def design(**fields):
    values = {"name": "pilot", "links": "4", **fields}
    return validate_study(StudyForm(**values))


def sessions(factory, study_id: int) -> list[ParticipantSession]:
    with factory() as db:
        return list(
            db.scalars(select(ParticipantSession).where(ParticipantSession.study_id == study_id).order_by("id"))
        )


def token_of(url: str) -> str:
    return urlsplit(url).path.rsplit("/", 1)[1]


def test_a_valid_form_gives_its_design():
    study, links = design(
        name="  pilot  ", algorithms=["jpal", "parenting"], setting="relaxed", p_rec="0.25", map_art=SMALL_MAP + "\n",
        answer_check="accept", completion_redirect_url="https://example.org/done?x=1", links="7",
    )  # fmt: skip
    assert links == 7 and study.name == "pilot" and study.algorithms == ("jpal", "parenting")
    assert (study.p_btfq, study.p_rec, study.p_atfq) == (None, 0.25, None)
    assert study.grid.art == tuple(SMALL_MAP.split("\n")) and study.answer_check == "accept"
    assert study.completion_redirect_url == "https://example.org/done?x=1"


@pytest.mark.parametrize(
    ("map_art", "reason"),
    [
        ("#####\n#A.G\n#####", "same, non-zero length"),
        ("#####\n#A?G#\n#####", "unknown map character '?'"),
        ("#####\n#AAG#\n#####", "exactly one agent"),
        ("#####\n#A..#\n#####", "exactly one agent"),
        ("#####\n#AWG#\n#####", "cannot be reached"),
        ("######\n#A#.G#\n######", "cannot be reached"),
        ("A" + "." * 20 + "G", "2 to 20 rows"),
        ("AG", "2 to 20 rows"),
    ],
)
def test_an_unplayable_map_is_refused_with_its_reason(map_art, reason):
    with pytest.raises(StudyValidationError) as error:
        design(map_art=map_art)
    assert set(error.value.errors) == {"map_art"} and reason in error.value.errors["map_art"]


@pytest.mark.parametrize(
    ("fields", "field", "reason"),
    [
        ({"p_btfq": "1.5"}, "p_btfq", "within [0, 1]"),
        ({"p_rec": "-0.1"}, "p_rec", "within [0, 1]"),
        ({"p_atfq": "nan"}, "p_atfq", "not a number"),
        ({"p_atfq": "٠.٥"}, "p_atfq", "not a number"),  # Arabic-Indic digits: ASCII only
        ({"max_participants": "١٢"}, "max_participants", "whole number"),
        ({"links": "５"}, "links", "0 to 1000"),  # fullwidth
        ({"idle_limit_min": "٣٠"}, "idle_limit_min", "whole number"),
        ({"robot_timeout_s": "３"}, "robot_timeout_s", "whole number"),
        ({"p_atfq": "lots"}, "p_atfq", "not a number"),
        ({"name": "   "}, "name", "1 to 200"),
        ({"algorithms": []}, "algorithms", "at least one"),
        ({"algorithms": ["jpal", "sarsa"]}, "algorithms", "unknown algorithm 'sarsa'"),
        ({"setting": "wild"}, "setting", "conservative"),
        ({"answer_check": "maybe"}, "answer_check", "retry"),
        ({"completion_redirect_url": "javascript:alert(1)"}, "completion_redirect_url", "http"),
        ({"completion_redirect_url": "ftp://example.org/"}, "completion_redirect_url", "http"),
        (
            {"completion_redirect_url": "https://example.org/?u={user}"},
            "completion_redirect_url",
            "unknown placeholder",
        ),
        ({"links": "-1"}, "links", "0 to 1000"),
        ({"links": "1001"}, "links", "0 to 1000"),
        ({"links": "ten"}, "links", "0 to 1000"),
    ],
)
def test_bad_fields_are_refused_with_their_reason(fields, field, reason):
    with pytest.raises(StudyValidationError) as error:
        design(**fields)
    assert reason in error.value.errors[field]


def test_study_names_are_cleaned_of_control_and_bidi_characters():
    cleaned, _links = design(name="pi\x00lot \u202egnp.exe\u200b ")
    assert cleaned.name == "pilot gnp.exe"
    with pytest.raises(StudyValidationError) as error:
        design(name="\x00\u202e")
    assert "1 to 200" in error.value.errors["name"]


def test_every_problem_is_reported_at_once():
    with pytest.raises(StudyValidationError) as error:
        design(name="", p_btfq="2", links="-1")
    assert set(error.value.errors) == {"name", "p_btfq", "links"}


def test_balanced_assignment_rotates_in_the_studys_order_and_evens_out_existing_counts():
    assert balanced_assignment(["jpal", "parenting"], {}, 5) == ["jpal", "parenting"] * 2 + ["jpal"]
    assert balanced_assignment(["a", "b", "c"], {"a": 2, "b": 1}, 4) == ["c", "b", "c", "a"]


def test_a_study_and_its_links_follow_the_design(factory):
    study, _ = design(algorithms=["jpal", "parenting"], p_btfq="0.5", map_art=SMALL_MAP, answer_check="accept")
    study_id, links = create_study(factory, study, 5, BASE)
    rows = sessions(factory, study_id)
    assert [link.session_id for link in links] == [row.id for row in rows]
    assert Counter(row.algorithm for row in rows) == {"jpal": 3, "parenting": 2}
    assert [link.algorithm for link in links] == [row.algorithm for row in rows]
    for link, row in zip(links, rows, strict=True):
        assert link.url.startswith(f"{BASE}/s/") and row.token_hash == hash_token(token_of(link.url))
        assert (row.p_btfq, row.p_rec, row.p_atfq, row.setting) == (0.5, 0.8, 0.8, "conservative")
        assert row.map_art == SMALL_MAP and row.answer_check == "accept" and row.status == "created"
    assert len({row.seed for row in rows}) == 5
    with factory() as db:
        stored = db.get(Study, study_id)
        openings = db.scalars(select(SessionEvent).order_by(SessionEvent.session_id, SessionEvent.seq)).all()
    assert stored.map_art == SMALL_MAP and stored.algorithms == ["jpal", "parenting"]
    # every session starts with its own agent's first question, served
    assert [(e.session_id, e.seq, e.event_type) for e in openings] == [(row.id, 0, "query_served") for row in rows]
    for event, row in zip(openings, rows, strict=True):
        payload = {k: v for k, v in event.payload.items() if k != "served_at"}
        assert payload == query_json(new_agent(row).pending, 0)


def test_the_default_map_is_island_navigation_and_names_are_unique(factory):
    study, _ = design()
    study_id, _ = create_study(factory, study, 1, BASE)
    assert sessions(factory, study_id)[0].map_art == "\n".join(ISLAND_NAVIGATION)
    with pytest.raises(StudyValidationError, match="already exists"):
        create_study(factory, study, 1, BASE)
    assert len(sessions(factory, study_id)) == 1


def test_more_links_keep_the_balance(factory):
    study, _ = design(algorithms=["jpal-ha", "jpal", "parenting"])
    study_id, _ = create_study(factory, study, 4, BASE)
    more = create_links(factory, study_id, 5, BASE)
    assert [link.algorithm for link in more] == ["jpal", "parenting", "jpal-ha", "jpal", "parenting"]
    assert Counter(row.algorithm for row in sessions(factory, study_id)) == {"jpal-ha": 3, "jpal": 3, "parenting": 3}
    with pytest.raises(StudyNotFound):
        create_links(factory, 999, 1, BASE)
    with pytest.raises(ValueError, match="1 to 1000"):
        create_links(factory, study_id, 1001, BASE)


def test_the_links_csv_and_its_data_uri(factory):
    study, _ = design(algorithms=["jpal", "parenting"])
    _, links = create_study(factory, study, 3, BASE)
    rows = list(csv.reader(io.StringIO(links_csv(links))))
    assert rows[0] == ["session_id", "algorithm", "url"]
    assert rows[1:] == [[str(link.session_id), link.algorithm, link.url] for link in links]
    uri = links_csv_data_uri(links)
    assert uri.startswith("data:text/csv;charset=utf-8,") and "\n" not in uri
    assert unquote(uri.split(",", 1)[1]) == links_csv(links)


def test_url_params_are_allow_listed_and_stored_on_the_first_open_only(factory):
    study, _ = design()
    study_id, links = create_study(factory, study, 2, BASE)
    token = token_of(links[0].url)
    assert not record_url_params(factory, token, {"utm_source": "mail"})  # nothing allow-listed
    first = {"PROLIFIC_PID": "p-123", "STUDY_ID": "s-9", "evil": "x", "SESSION_ID": "y" * 201}
    assert record_url_params(factory, token, first)
    assert not record_url_params(factory, token, {"PROLIFIC_PID": "someone-else"})
    assert not record_url_params(factory, "A" * 32, {"PROLIFIC_PID": "nobody"})
    first_row, second_row = sessions(factory, study_id)
    assert first_row.url_params == {"PROLIFIC_PID": "p-123", "STUDY_ID": "s-9"} and second_row.url_params == {}


def test_the_completion_url_carries_the_code_once_finished(factory):
    study, _ = design(completion_redirect_url="https://example.org/done?study=7")
    _, links = create_study(factory, study, 1, BASE)
    token = token_of(links[0].url)
    assert completion_url(factory, token, {"status": "running", "completion_code": None}) is None
    url = completion_url(factory, token, {"status": "finished", "completion_code": "AB12-CD34"})
    assert url.startswith("https://example.org/done?") and parse_qs(urlsplit(url).query) == {
        "study": ["7"],
        "cc": ["AB12-CD34"],
    }
    plain, _ = design(name="no redirect")
    _, other = create_study(factory, plain, 1, BASE)
    assert completion_url(factory, token_of(other[0].url), {"status": "finished", "completion_code": "X"}) is None


def test_the_monitor_flags_idle_running_sessions_and_measures_time_active(factory):
    from datetime import UTC, datetime, timedelta

    from app.services.studies.monitor import snapshot

    study, _ = design()
    study_id, _ = create_study(factory, study, 2, BASE)
    started = datetime(2030, 1, 1, 12, 0, tzinfo=UTC)
    with factory() as db, db.begin():
        running = db.scalars(select(ParticipantSession).order_by("id")).first()
        running.status, running.started_at = "running", started
        running.last_activity_at = started + timedelta(minutes=5)
    soon = snapshot(factory, study_id, now=started + timedelta(minutes=6))
    later = snapshot(factory, study_id, now=started + timedelta(minutes=7, seconds=1))
    assert soon["sessions"][0]["active_seconds"] == 300 and soon["sessions"][0]["idle_seconds"] == 60
    assert [row["idle"] for row in soon["sessions"]] == [False, False]
    assert [row["idle"] for row in later["sessions"]] == [True, False] and later["counts"]["idle"] == 1
    assert later["counts"]["running"] == 1 and later["counts"]["created"] == 1
