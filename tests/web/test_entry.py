"""The entry link over HTTP: redirects, cookies, the pages for full/paused/closed/completed and
unknown links, escaping of hostile ids, the dashboard's entry card, state buttons, form
validation and seed search, and a timed-out session's API (app.web.entry, entry_dashboard)."""

from __future__ import annotations

import re
import subprocess
import sys
from datetime import timedelta
from urllib.parse import urlsplit

import pytest
from sqlalchemy import update

from app.db.models import ParticipantSession, Study, utc_now
from tests.web.login_helpers import log_in_as

HOSTILE = '<script>alert("x")</script>'


@pytest.fixture
def csrf(client) -> str:
    return log_in_as(client)


def new_study(client, csrf: str, **fields) -> tuple[int, str]:
    data = {"name": "entry", "algorithms": ["jpal-ha"], "setting": "conservative", "answer_check": "retry"}
    data |= {"links": "0", "idle_limit_min": "30", "count_inactive": "on", "csrf_token": csrf, **fields}
    response = client.post("/dashboard/studies/new", data=data)
    assert response.status_code == 201, response.text
    study_id = int(re.search(r'href="/dashboard/studies/(\d+)"', response.text).group(1))
    page = client.get(f"/dashboard/studies/{study_id}").text
    key = re.search(r'<code id="entry-link">http://testserver/join/([A-Za-z0-9_-]+)</code>', page).group(1)
    return study_id, key


def test_an_arrival_is_sent_to_a_new_session_and_its_cookie_brings_it_back(client, csrf):
    _, key = new_study(client, csrf)
    first = client.get(f"/join/{key}", follow_redirects=False)
    assert first.status_code == 303 and first.headers["location"].startswith("/s/")
    cookie = first.headers["set-cookie"]
    assert "HttpOnly" in cookie and f"Path=/join/{key}" in cookie and "samesite=lax" in cookie.lower()
    assert client.get(first.headers["location"]).status_code == 200
    again = client.get(f"/join/{key}", follow_redirects=False)  # the client sends the cookie back
    assert again.headers["location"] == first.headers["location"]
    client.cookies.clear()
    assert client.get(f"/join/{key}", follow_redirects=False).headers["location"] != first.headers["location"]


@pytest.mark.parametrize("key", ["A" * 22, "short", "%3Cscript%3E" * 3, "a" * 65])
def test_an_unknown_or_malformed_key_gets_a_404_page(client, key):
    response = client.get(f"/join/{key}")
    assert response.status_code == 404 and "This study link is not valid" in response.text


def test_a_full_study_shows_its_page_with_the_screenout_link_escaped(client, csrf):
    _, key = new_study(
        client, csrf, max_participants="1", screenout_redirect_url="https://p.example/so?a=1&b={PROLIFIC_PID}"
    )
    assert client.get(f"/join/{key}", follow_redirects=False).status_code == 303
    client.cookies.clear()
    full = client.get(f"/join/{key}", params={"PROLIFIC_PID": HOSTILE})
    assert full.status_code == 200 and 'data-entry="full"' in full.text and "This study is full" in full.text
    assert HOSTILE not in full.text
    link = re.search(r'id="entry-redirect" class="btn" href="([^"]+)"', full.text).group(1)
    assert link.startswith("https://p.example/so?a=1&amp;b=%3Cscript%3E")


def test_pause_close_and_reopen_from_the_study_page(client, csrf):
    study_id, key = new_study(client, csrf)
    for state, title in (("paused", "This study is paused"), ("closed", "This study is closed")):
        response = client.post(
            f"/dashboard/studies/{study_id}/entry-state",
            data={"state": state, "csrf_token": csrf},
            follow_redirects=False,
        )
        assert response.status_code == 303
        assert title in client.get(f"/join/{key}").text
        assert f"State: <strong>{state}</strong>" in client.get(f"/dashboard/studies/{study_id}").text
    client.post(f"/dashboard/studies/{study_id}/entry-state", data={"state": "open", "csrf_token": csrf})
    assert client.get(f"/join/{key}", follow_redirects=False).status_code == 303
    bad = client.post(f"/dashboard/studies/{study_id}/entry-state", data={"state": "gone", "csrf_token": csrf})
    assert bad.status_code == 422 and "one of open, paused, closed" in bad.text


def test_the_hostile_id_is_shown_escaped_in_the_monitor_and_the_completed_page(client, csrf, manager):
    study_id, key = new_study(client, csrf, completion_code_mode="fixed", fixed_completion_code="FIXED-1")
    arrival = {"PROLIFIC_PID": HOSTILE, "SESSION_ID": "s-1"}
    client.get(f"/join/{key}", params=arrival, follow_redirects=False)
    page = client.get(f"/dashboard/studies/{study_id}").text
    assert HOSTILE not in page and "&lt;script&gt;alert(&#34;x&#34;)&lt;/script&gt; (prolific)" in page
    monitor = client.get(f"/dashboard/api/studies/{study_id}/monitor").json()["sessions"]
    assert [(row["platform"], row["platform_id"]) for row in monitor] == [("prolific", HOSTILE)]
    with manager.session_factory() as db, db.begin():
        db.execute(update(ParticipantSession).values(status="finished"))
    client.cookies.clear()
    done = client.get(f"/join/{key}", params=arrival)  # a new browser with the matching SESSION_ID
    assert "You have already completed this study" in done.text and "FIXED-1" in done.text
    stranger = client.get(f"/join/{key}", params={"PROLIFIC_PID": HOSTILE})
    assert stranger.status_code == 403 and "FIXED-1" not in stranger.text


def test_bad_entry_fields_give_the_form_again_with_the_reasons(client, csrf):
    data = {"name": "bad", "algorithms": ["jpal"], "links": "1", "csrf_token": csrf}
    data |= {"max_participants": "-3", "seed_policy": "list", "seeds": "1, two", "idle_limit_min": "0"}
    data |= {"completion_code_mode": "fixed", "screenout_redirect_url": "https://x.example/?{nope}"}
    response = client.post("/dashboard/studies/new", data=data)
    assert response.status_code == 422
    for label in ("Maximum participants", "Seeds", "Inactivity limit", "Screen-out redirect URL"):
        assert f"<li>{label}:" in response.text


def test_a_timed_out_session_says_so_and_refuses_answers_with_409(client, csrf, manager):
    study_id, key = new_study(client, csrf, screenout_redirect_url="https://p.example/so", screenout_code="TIMEOUT")
    token = client.get(f"/join/{key}", follow_redirects=False).headers["location"].rsplit("/", 1)[1]
    with manager.session_factory() as db, db.begin():
        db.execute(update(ParticipantSession).values(last_activity_at=utc_now() - timedelta(minutes=31)))
    state = client.get(f"/api/sessions/{token}").json()
    assert state["status"] == "timed_out" and state["screenout_url"] == "https://p.example/so?cc=TIMEOUT"
    answer = {"seq": 0, "kind": "episode_gate", "response_ms": 5}
    refused = client.post(f"/api/sessions/{token}/answers", json=answer)
    assert refused.status_code == 409 and "timed out after 30 minutes" in refused.json()["detail"]
    assert "timed_out" in client.get(f"/dashboard/studies/{study_id}").text


def test_the_seed_search_is_bounded_and_ranks_by_distance(client, csrf):
    found = client.get("/dashboard/api/seeds", params={"algorithm": "jpal-ha", "candidates": 3, "top": 2, "first": 40})
    assert found.status_code == 200
    body = found.json()
    distances = [seed["distance"] for seed in body["seeds"]]
    assert distances == sorted(distances) and len(distances) == min(2, body["optimal"])
    assert all(40 <= seed["seed"] < 43 for seed in body["seeds"])
    for params in ({"candidates": 21}, {"algorithm": "sarsa"}, {"p_btfq": "2"}, {"setting": "wild"}):
        response = client.get("/dashboard/api/seeds", params=params)
        assert response.status_code == 422, params


@pytest.mark.subprocess
def test_jpal_link_entry_prints_the_studys_entry_link(tmp_path, data_dir_database):
    from tests.databases import jpal_env

    env = jpal_env(tmp_path, data_dir_database, JPAL_BASE_URL="http://lab.example")
    command = [sys.executable, "-m", "app.cli", "link", "--entry", "--study", "sheet"]
    printed = [subprocess.run(command, env=env, capture_output=True, text=True, check=True).stdout for _ in range(2)]
    assert printed[0] == printed[1]  # one link per study
    url = urlsplit(printed[0].strip())
    assert (url.netloc, url.path.startswith("/join/")) == ("lab.example", True)
    from app.db.engine import make_engine, make_session_factory

    with make_session_factory(make_engine(data_dir_database))() as db:
        assert db.query(Study.entry_key).filter_by(name="sheet").scalar() == url.path.rsplit("/", 1)[1]


# ---- issue 26: who can resume, bounded creation, the viewer ---------------------------------------


def test_a_stranger_with_only_the_pid_gets_a_page_that_says_where_to_continue(client, csrf):
    _, key = new_study(client, csrf)
    victim = client.get(f"/join/{key}", params={"PROLIFIC_PID": "victim", "SESSION_ID": "v"}, follow_redirects=False)
    assert victim.status_code == 303
    client.cookies.clear()
    stranger = client.get(f"/join/{key}", params={"PROLIFIC_PID": "victim"}, follow_redirects=False)
    assert stranger.status_code == 403 and "set-cookie" not in stranger.headers and "/s/" not in stranger.text
    assert 'data-entry="elsewhere"' in stranger.text and "contact the researcher" in stranger.text


def test_too_many_new_sessions_from_one_client_get_429_with_retry_after(client, csrf):
    _, key = new_study(client, csrf, entry_rate_limit="2")
    for number in range(2):
        client.cookies.clear()
        assert (
            client.get(f"/join/{key}", params={"participant": str(number)}, follow_redirects=False).status_code == 303
        )
    client.cookies.clear()
    refused = client.get(f"/join/{key}", params={"participant": "2"}, follow_redirects=False)
    assert refused.status_code == 429 and 0 < int(refused.headers["retry-after"]) <= 600
    assert 'data-entry="busy"' in refused.text


def test_a_study_that_requires_an_id_refuses_an_arrival_without_one(client, csrf):
    _, key = new_study(client, csrf, require_recruitment_id="on")
    refused = client.get(f"/join/{key}", follow_redirects=False)
    assert refused.status_code == 400 and 'data-entry="no_id"' in refused.text
    assert client.get(f"/join/{key}", params={"participant": "1"}, follow_redirects=False).status_code == 303


@pytest.mark.parametrize(
    ("fields", "label"),
    [
        ({"resume_policy": "anyone"}, "Resuming in a new browser"),
        ({"entry_rate_limit": "-1"}, "New sessions per address"),
        ({"start_deadline_min": "x"}, "Start deadline"),
    ],
)
def test_bad_guard_fields_give_the_form_again_with_the_reason(client, csrf, fields, label):
    data = {"name": "bad", "algorithms": ["jpal"], "links": "0", "csrf_token": csrf, **fields}
    response = client.post("/dashboard/studies/new", data=data)
    assert response.status_code == 422 and f"<li>{label}:" in response.text


def test_the_viewer_sees_no_entry_link_and_cannot_issue_an_access_link(client, csrf, manager):
    study_id, key = new_study(client, csrf)
    client.get(f"/join/{key}", params={"participant": "7"}, follow_redirects=False)
    session_id = client.get(f"/dashboard/api/studies/{study_id}/monitor").json()["sessions"][0]["id"]
    issued = client.post(f"/dashboard/sessions/{session_id}/access-link", data={"csrf_token": csrf})
    assert issued.status_code == 200 and issued.headers["cache-control"] == "no-store"
    link = re.search(r'id="access-link" class="mono" readonly value="http://testserver/s/([^"]+)"', issued.text)
    assert client.get(f"/api/sessions/{link.group(1)}").json()["status"] == "created"
    from app.services.accounts.access import share

    viewer_csrf = log_in_as(client, "viewer", role="viewer")
    share(manager.session_factory, study_id, "viewer")
    page = client.get(f"/dashboard/studies/{study_id}")
    assert page.status_code == 200 and key not in page.text and 'id="entry-link-hidden"' in page.text
    refused = client.post(f"/dashboard/sessions/{session_id}/access-link", data={"csrf_token": viewer_csrf})
    assert refused.status_code == 403


def test_the_state_says_when_an_open_page_should_look_again_for_a_timeout(client, csrf, manager):
    _, key = new_study(client, csrf, idle_limit_min="1")
    token = client.get(f"/join/{key}", follow_redirects=False).headers["location"].rsplit("/", 1)[1]
    assert 55 <= client.get(f"/api/sessions/{token}").json()["idle_timeout_in"] <= 60
    with manager.session_factory() as db, db.begin():
        db.execute(update(ParticipantSession).values(last_activity_at=utc_now() - timedelta(seconds=61)))
    state = client.get(f"/api/sessions/{token}").json()
    assert (state["status"], state["idle_timeout_in"]) == ("timed_out", None)
