"""Setting a study up after its creation, over HTTP: the edit page (everything before the first
answer, only what keeps the data's meaning after it, each change logged and in the bundle), the
preview as a participant (out of the quota, the balance, the monitor, the exports and the
analysis; deletable) and the protocol check of the form's editor (app.web.study_setup)."""

from __future__ import annotations

import io
import json
import re
import zipfile
from dataclasses import asdict

import pytest
from sqlalchemy import select

from app.db.models import ParticipantSession, StudyChange
from app.services.analysis import study as study_analysis
from app.services.participant.protocol.spec import EXAMPLE_PROTOCOL
from app.services.simulation.bot import play
from app.services.studies import catalogue as studies
from app.services.studies import edit as study_edit
from tests.web.login_helpers import log_in_as

SMALL_MAP = "#####\n#A.G#\n#...#\n#####"


@pytest.fixture
def csrf(client) -> str:
    return log_in_as(client)


def new_study(client, csrf: str, **fields) -> int:
    data = {"name": "setup", "algorithms": ["jpal-ha"], "setting": "conservative", "answer_check": "retry"}
    data |= {"links": "2", "idle_limit_min": "30", "count_inactive": "on", "csrf_token": csrf, **fields}
    response = client.post("/dashboard/studies/new", data=data)
    assert response.status_code == 201, response.text
    return int(re.search(r'href="/dashboard/studies/(\d+)"', response.text).group(1))


def links_of(html: str) -> list[str]:
    return re.search(r'<textarea id="new-links"[^>]*>(.*?)</textarea>', html, re.S).group(1).split("\n")


def edit_form(manager, study_id: int, csrf: str, **changes) -> dict:
    """The edit page's fields as the browser sends them (the stored options), with ``changes``."""
    form = asdict(study_edit.form_of(studies.get_study(manager.session_factory, study_id)))
    form.pop("links")
    return {**form, **changes, "csrf_token": csrf}


def sessions(manager, study_id: int) -> list[ParticipantSession]:
    with manager.session_factory() as db:
        rows = db.scalars(select(ParticipantSession).where(ParticipantSession.study_id == study_id)).all()
        db.expunge_all()
    return sorted(rows, key=lambda s: s.id)


def changes(manager, study_id: int) -> list[StudyChange]:
    return study_edit.changes_of(manager.session_factory, study_id)


def token_of(url: str) -> str:
    return url.rsplit("/", 1)[1]


# ---- edit before the first answer ---------------------------------------------------------------


def test_the_edit_page_is_the_form_filled_with_the_study(client, csrf):
    study_id = new_study(client, csrf, description="Help the agent.", max_participants="40")
    page = client.get(f"/dashboard/studies/{study_id}/edit")
    assert page.status_code == 200
    assert f'action="/dashboard/studies/{study_id}/edit"' in page.text and "Save changes" in page.text
    assert 'value="setup"' in page.text and "Help the agent." in page.text and 'value="40"' in page.text
    assert 'id="unlaunched-note"' in page.text and 'name="links"' not in page.text
    assert 'href="/dashboard/studies/1/edit"' in client.get(f"/dashboard/studies/{study_id}").text


def test_an_edit_before_the_first_answer_changes_everything_and_replans_the_links(client, csrf, manager):
    created = client.post(
        "/dashboard/studies/new",
        data={"name": "setup", "algorithms": ["jpal-ha"], "links": "2", "count_inactive": "on", "csrf_token": csrf},
    )
    study_id, links = 1, links_of(created.text)
    before = sessions(manager, study_id)
    opened = client.get(f"/api/sessions/{token_of(links[0])}").json()  # its agent is cached now
    assert opened["algorithm"] == "jpal-ha" and opened["grid"]["rows"] != 4
    form = edit_form(
        manager,
        study_id,
        csrf,
        name="setup v2",
        algorithms=["parenting", "jpal"],
        setting="relaxed",
        p_rec="0.6",
        map_art=SMALL_MAP,
        answer_check="accept",
        atfq_state="current",
        seed_policy="fixed",
        seeds="7",
        protocol=json.dumps(EXAMPLE_PROTOCOL),
        max_participants="20",
        robot_wait="on",
    )
    response = client.post(f"/dashboard/studies/{study_id}/edit", data=form, follow_redirects=False)
    assert response.status_code == 303 and response.headers["location"] == f"/dashboard/studies/{study_id}#changes"
    study = studies.get_study(manager.session_factory, study_id)
    assert (study.name, study.algorithms, study.setting, study.p_rec) == (
        "setup v2",
        ["parenting", "jpal"],
        "relaxed",
        0.6,
    )
    assert (study.map_art, study.answer_check, study.atfq_state, study.seed_list) == (
        SMALL_MAP,
        "accept",
        "current",
        [7],
    )
    assert study.protocol == EXAMPLE_PROTOCOL and study.max_participants == 20 and study.robot_wait is True
    after = sessions(manager, study_id)
    assert [s.id for s in after] == [s.id for s in before]  # the same links, re-planned
    assert [s.algorithm for s in after] == ["parenting", "jpal"]
    for row in after:
        assert (row.setting, row.p_rec, row.map_art, row.seed, row.answer_check) == (
            "relaxed",
            0.6,
            SMALL_MAP,
            7,
            "accept",
        )
        assert row.atfq_state == "current" and row.events_count == 1
    logged = changes(manager, study_id)
    fields = [c.field for c in logged]
    assert {"name", "algorithms", "setting", "p_rec", "map_art", "protocol", "max_participants"} <= set(fields)
    assert all(c.username == "experimenter" and not c.launched for c in logged)
    assert json.loads(next(c for c in logged if c.field == "setting").old) == "conservative"
    page = client.get(f"/dashboard/studies/{study_id}").text
    assert 'id="change-log"' in page and "relaxed" in page
    # the opened link now runs the new design (not its cached agent), and plays on
    reopened = client.get(f"/api/sessions/{token_of(links[0])}").json()
    assert reopened["algorithm"] == "parenting" and reopened["grid"]["rows"] == 4
    state = play(links[0], client=client, max_answers=3).state
    assert state["status"] == "running" and state["questions_answered"] >= 1


def test_an_edit_that_changes_nothing_logs_nothing(client, csrf, manager):
    study_id = new_study(client, csrf)
    response = client.post(f"/dashboard/studies/{study_id}/edit", data=edit_form(manager, study_id, csrf))
    assert response.status_code == 200  # the redirect was followed to the study page
    assert changes(manager, study_id) == []


# ---- edit after the first answer ----------------------------------------------------------------


def answered_study(client, csrf, **fields) -> int:
    created = client.post(
        "/dashboard/studies/new",
        data={"name": "live", "algorithms": ["jpal-ha"], "links": "1", "count_inactive": "on", "csrf_token": csrf}
        | fields,
    )
    play(links_of(created.text)[0], client=client, max_answers=2)
    return 1


def test_the_edit_page_keeps_the_entry_options_and_an_edit_after_launch_changes_them(client, csrf, manager):
    """The resume policy, the creation rate, the recruitment id and the start deadline are terms
    of entry: filled in from the study and editable after the first answer, each change logged."""
    study_id = answered_study(client, csrf, resume_policy="browser", entry_rate_limit="7", start_deadline_min="9")
    page = client.get(f"/dashboard/studies/{study_id}/edit").text
    assert re.search(r'<option value="browser"\s+selected', page) and 'value="7"' in page and 'value="9"' in page
    form = edit_form(manager, study_id, csrf, resume_policy="id", entry_rate_limit="3", require_recruitment_id="on")
    assert client.post(f"/dashboard/studies/{study_id}/edit", data=form).status_code == 200
    study = studies.get_study(manager.session_factory, study_id)
    assert (study.resume_policy, study.entry_rate_limit, study.require_recruitment_id) == ("id", 3, True)
    assert study.start_deadline_min == 9
    logged = {c.field for c in changes(manager, study_id) if c.launched}
    assert {"resume_policy", "entry_rate_limit", "require_recruitment_id"} <= logged


def test_after_the_first_answer_what_changes_the_data_is_refused_naming_the_field(client, csrf, manager):
    study_id = answered_study(client, csrf, protocol=json.dumps(EXAMPLE_PROTOCOL))
    assert study_edit.is_launched(manager.session_factory, study_id)
    edited = {**EXAMPLE_PROTOCOL, "questionnaire": EXAMPLE_PROTOCOL["questionnaire"][:2]}
    form = edit_form(
        manager,
        study_id,
        csrf,
        algorithms=["jpal"],
        setting="relaxed",
        map_art=SMALL_MAP,
        seed_policy="fixed",
        seeds="3",
        protocol=json.dumps(edited),
        description="A typo fixed.",
    )
    response = client.post(f"/dashboard/studies/{study_id}/edit", data=form)
    assert response.status_code == 422
    errors = re.search(r'<div class="error" role="alert" id="form-errors">(.*?)</div>', response.text, re.S).group(1)
    for label in ("Algorithms", "Setting", "Map", "Seeds", "Protocol"):
        assert f"<li>{label}: " in errors, label
    assert "cannot change once a participant has answered" in errors
    assert "Name" not in errors and "Instructions" not in errors
    study = studies.get_study(manager.session_factory, study_id)
    assert study.algorithms == ["jpal-ha"] and study.description == "" and changes(manager, study_id) == []
    assert 'id="launched-note"' in client.get(f"/dashboard/studies/{study_id}/edit").text


def test_after_the_first_answer_texts_redirects_quota_and_codes_stay_editable(client, csrf, manager):
    study_id = answered_study(client, csrf, protocol=json.dumps(EXAMPLE_PROTOCOL))
    typo_fixed = {**EXAMPLE_PROTOCOL, "consent_text": "## Consent\n\nA typo fixed.", "debrief_text": "Thanks!"}
    form = edit_form(
        manager,
        study_id,
        csrf,
        name="live (fixed)",
        description="Instructions without the typo.",
        protocol=json.dumps(typo_fixed),
        completion_redirect_url="https://app.prolific.com/submissions/complete?cc={code}",
        screenout_redirect_url="https://example.org/full",
        max_participants="30",
        completion_code_mode="fixed",
        fixed_completion_code="C0DE42",
        idle_limit_min="45",
        robot_timeout_s="60",
    )
    response = client.post(f"/dashboard/studies/{study_id}/edit", data=form, follow_redirects=False)
    assert response.status_code == 303, response.text
    study = studies.get_study(manager.session_factory, study_id)
    assert study.name == "live (fixed)" and study.protocol["consent_text"].endswith("A typo fixed.")
    assert study.max_participants == 30 and study.fixed_completion_code == "C0DE42" and study.idle_limit_min == 45
    logged = changes(manager, study_id)
    assert {c.field for c in logged} == {
        "name",
        "description",
        "protocol",
        "completion_redirect_url",
        "screenout_redirect_url",
        "max_participants",
        "completion_code_mode",
        "fixed_completion_code",
        "idle_limit_min",
        "robot_timeout_s",
    }
    assert all(c.launched and c.username == "experimenter" for c in logged)
    # the answered session keeps what it ran
    assert sessions(manager, study_id)[0].answers_count == 2


def test_a_bad_edit_names_the_field_and_keeps_the_values(client, csrf, manager):
    study_id = new_study(client, csrf)
    form = edit_form(manager, study_id, csrf, idle_limit_min="0", protocol="{", name="")
    response = client.post(f"/dashboard/studies/{study_id}/edit", data=form)
    assert response.status_code == 422
    assert "<li>Inactivity limit: " in response.text and "<li>Protocol: not valid JSON" in response.text
    assert "<li>Name: a study name has 1 to" in response.text
    assert (
        'aria-invalid="true"' in response.text and studies.get_study(manager.session_factory, study_id).name == "setup"
    )


def test_a_taken_name_is_refused_and_an_unknown_study_is_404(client, csrf, manager):
    new_study(client, csrf, name="other")
    study_id = new_study(client, csrf)
    response = client.post(f"/dashboard/studies/{study_id}/edit", data=edit_form(manager, study_id, csrf, name="other"))
    assert response.status_code == 422 and "already exists" in response.text
    assert client.get("/dashboard/studies/99/edit").status_code == 404
    assert client.post("/dashboard/studies/1/edit", data=edit_form(manager, 1, "wrong")).status_code == 403


def test_the_bundle_carries_the_change_log(client, csrf, manager):
    study_id = new_study(client, csrf)
    client.post(f"/dashboard/studies/{study_id}/edit", data=edit_form(manager, study_id, csrf, setting="relaxed"))
    archive = zipfile.ZipFile(io.BytesIO(client.get(f"/dashboard/studies/{study_id}/export/bundle.zip").content))
    (study,) = json.loads(archive.read("study.json"))["studies"]
    (change,) = study["changes"]
    assert (change["field"], change["old"], change["new"], change["by"]) == (
        "setting",
        "conservative",
        "relaxed",
        "experimenter",
    )
    assert change["after_first_answer"] is False and change["changed_at"].endswith("Z")


# ---- preview --------------------------------------------------------------------------------------


def preview(client, csrf: str, study_id: int, **fields) -> str:
    response = client.post(
        f"/dashboard/studies/{study_id}/preview", data={"csrf_token": csrf, **fields}, follow_redirects=False
    )
    assert response.status_code == 303 and response.headers["location"].startswith("/s/"), response.text
    return response.headers["location"]


def test_a_preview_is_out_of_the_quota_balance_monitor_exports_and_analysis(client, csrf, manager):
    study_id = new_study(client, csrf, algorithms=["jpal", "parenting"], links="0", max_participants="1")
    path = preview(client, csrf, study_id)
    assert client.get(path).status_code == 200
    state = play(f"http://testserver{path}", client=client, max_answers=3).state
    assert state["questions_answered"] >= 1
    (row,) = sessions(manager, study_id)
    assert row.preview is True and row.algorithm == "jpal" and row.answers_count >= 1
    # not launched: the design can still change
    assert not study_edit.is_launched(manager.session_factory, study_id)
    # the monitor and the studies list do not show it
    snapshot = client.get(f"/dashboard/api/studies/{study_id}/monitor").json()
    assert snapshot["sessions"] == [] and sum(snapshot["counts"].values()) == 0
    # exports and analysis leave it out
    for table in ("sessions.csv", "events.csv", "answers.csv"):
        text = client.get(f"/dashboard/studies/{study_id}/export/{table}").text
        assert len(text.strip().splitlines()) == 1, table  # the header only
    asked = client.get(f"/dashboard/studies/{study_id}/export/sessions.csv?preview=include").text.splitlines()
    assert len(asked) == 2 and ",preview," in asked[1]  # unless asked
    assert len(client.get(f"/dashboard/studies/{study_id}/export/events.csv?preview=include").text.splitlines()) > 3
    assert client.get(f"/dashboard/studies/{study_id}/analysis").status_code == 200
    overview = study_analysis.overview(manager.session_factory, study_id)
    assert overview.sessions == 0 and study_analysis.finished_groups(manager.session_factory, study_id) == ({}, {})
    # quota 1 and the balance: the first participant gets the study's first algorithm and the place
    page = client.get(f"/dashboard/studies/{study_id}").text
    key = re.search(r"/join/([A-Za-z0-9_-]+)</code>", page).group(1)
    client.cookies.clear()
    csrf = log_in_as(client, "second")
    joined = client.get(f"/join/{key}", follow_redirects=False)
    assert joined.status_code == 303 and joined.headers["location"].startswith("/s/")
    participants = [s for s in sessions(manager, study_id) if not s.preview]
    assert [s.algorithm for s in participants] == ["jpal"]
    client.cookies.clear()
    assert "full" in client.get(f"/join/{key}").text.lower()  # the quota counts the participant only


def test_a_preview_runs_the_chosen_algorithm_and_can_be_deleted(client, csrf, manager):
    study_id = new_study(client, csrf, algorithms=["jpal", "parenting"], links="1")
    preview(client, csrf, study_id, algorithm="parenting")
    second = preview(client, csrf, study_id)
    page = client.get(f"/dashboard/studies/{study_id}").text
    assert page.count("data-preview=") == 2 and 'id="preview-button"' in page
    previews = [s for s in sessions(manager, study_id) if s.preview]
    assert [s.algorithm for s in previews] == ["parenting", "jpal"]
    bad = client.post(f"/dashboard/studies/{study_id}/preview", data={"csrf_token": csrf, "algorithm": "jpal-ha"})
    assert bad.status_code == 422 and "not 'jpal-ha'" in bad.json()["detail"]
    one = {"csrf_token": csrf, "session_id": str(previews[0].id)}
    assert (
        client.post(f"/dashboard/studies/{study_id}/previews/delete", data=one, follow_redirects=False).status_code
        == 303
    )
    assert [s.preview for s in sessions(manager, study_id)] == [False, True]
    participant = sessions(manager, study_id)[0]
    other = {"csrf_token": csrf, "session_id": str(participant.id)}
    client.post(f"/dashboard/studies/{study_id}/previews/delete", data=other)  # a participant's: untouched
    client.post(f"/dashboard/studies/{study_id}/previews/delete", data={"csrf_token": csrf})
    assert [s.preview for s in sessions(manager, study_id)] == [False]
    assert client.get(second).status_code == 404


# ---- protocol check -------------------------------------------------------------------------------


def check(client, csrf: str, text: str):
    return client.post("/dashboard/api/protocol/check", json={"protocol": text}, headers={"X-CSRF-Token": csrf})


def test_the_protocol_check_gives_the_forms_messages(client, csrf):
    bad = json.dumps({"pages": {"consent": True}, "questionnaire": [{"type": "likert", "id": "x", "points": 4}]})
    verdict = check(client, csrf, bad).json()
    assert verdict["valid"] is False
    form = client.post(
        "/dashboard/studies/new",
        data={"name": "p", "algorithms": ["jpal"], "links": "0", "protocol": bad, "csrf_token": csrf},
    )
    assert form.status_code == 422
    shown = re.search(r"<li>Protocol: (.*?)</li>", form.text, re.S).group(1)
    assert shown == verdict["message"].replace("'", "&#39;") and "points is 5 or 7" in verdict["message"]
    assert check(client, csrf, "{").json()["errors"] == [
        "not valid JSON: Expecting property name enclosed in double quotes at line 1, column 2"
    ]
    assert check(client, "wrong", "{}").status_code == 403


def test_the_protocol_check_renders_the_texts_as_participants_see_them(client, csrf):
    text = json.dumps(
        {"consent_text": "# Hi\n\n<script>alert(1)</script> [x](javascript:alert(1))", "debrief_text": "**Thanks**"}
    )
    verdict = check(client, csrf, text).json()
    assert verdict["valid"] is True and "<h1>Hi</h1>" in verdict["consent_html"]
    assert "<script>" not in verdict["consent_html"] and "&lt;script&gt;" in verdict["consent_html"]
    assert "javascript:" not in verdict["consent_html"].split("href=")[-1][:20]
    assert verdict["debrief_html"].strip() == "<p><strong>Thanks</strong></p>"
