import csv
import io
import json
import re
from collections import Counter
from urllib.parse import unquote, urlsplit

import pytest
from argon2 import PasswordHasher
from sqlalchemy import select

from app.db.models import ParticipantSession
from app.services.accounts import users as accounts
from app.services.accounts.users import create_user
from app.services.simulation.bot import play

PASSWORD = "correct horse battery"
STUDY_FORM = {
    "name": "pilot",
    "description": "Please help the agent.",
    "algorithms": ["jpal", "parenting"],
    "setting": "conservative",
    "p_btfq": "",
    "p_rec": "",
    "p_atfq": "",
    "map_art": "",
    "answer_check": "retry",
    "completion_redirect_url": "",
    "links": "5",
}
CSRF_FIELD = re.compile(r'name="csrf_token" value="([^"]+)"')


@pytest.fixture(autouse=True)
def _cheap_password_hashes(monkeypatch):
    # Real argon2 and the real login form, with cheap parameters so that each login is fast.
    monkeypatch.setattr(accounts, "_hasher", PasswordHasher(time_cost=1, memory_cost=1024, parallelism=1))


def csrf_of(html: str) -> str:
    match = CSRF_FIELD.search(html)
    assert match, "no CSRF field on the page"
    return match.group(1)


def log_in(client, manager, username: str = "alice", next_path: str = "/dashboard"):
    create_user(manager.session_factory, username, PASSWORD)
    token = csrf_of(client.get("/login").text)
    form = {"username": username, "password": PASSWORD, "next": next_path, "csrf_token": token}
    return client.post("/login", data=form, follow_redirects=False)


@pytest.fixture
def csrf(client, manager) -> str:
    """Log the client in; the session's CSRF token (taken from a dashboard page)."""
    assert log_in(client, manager).status_code == 303
    return csrf_of(client.get("/dashboard/studies/new").text)


def new_study(client, csrf: str, **fields):
    return client.post("/dashboard/studies/new", data={**STUDY_FORM, **fields, "csrf_token": csrf})


def links_of(html: str) -> list[str]:
    match = re.search(r'<textarea id="new-links"[^>]*>(.*?)</textarea>', html, re.S)
    assert match, "no new-links textarea"
    return match.group(1).split("\n")


def token_of(url: str) -> str:
    return urlsplit(url).path.rsplit("/", 1)[1]


def study_id_of(html: str) -> int:
    return int(re.search(r'href="/dashboard/studies/(\d+)"', html).group(1))


# ---- login --------------------------------------------------------------------------------------


@pytest.mark.parametrize("path", ["/dashboard", "/dashboard/studies/new", "/dashboard/studies/1"])
def test_dashboard_pages_without_login_redirect_to_the_login_page(client, path):
    response = client.get(path, follow_redirects=False)
    assert response.status_code == 303 and response.headers["location"] == f"/login?next={path}"


@pytest.mark.parametrize("path", ["/dashboard/api/studies/1/monitor", "/dashboard/api/studies/1/monitor/stream"])
def test_the_monitor_api_without_login_is_401(client, path):
    response = client.get(path)
    assert response.status_code == 401 and response.json()["detail"] == "log in first"


def test_the_login_page_carries_a_csrf_token_and_login_without_it_is_403(client, manager):
    create_user(manager.session_factory, "alice", PASSWORD)
    page = client.get("/login")
    assert page.status_code == 200 and csrf_of(page.text)
    response = client.post("/login", data={"username": "alice", "password": PASSWORD}, follow_redirects=False)
    assert response.status_code == 403
    assert client.get("/dashboard", follow_redirects=False).status_code == 303


@pytest.mark.parametrize(("username", "password"), [("alice", "not the password"), ("nobody", PASSWORD)])
def test_a_wrong_password_gets_the_login_page_again_with_a_generic_message(client, manager, username, password):
    create_user(manager.session_factory, "alice", PASSWORD)
    token = csrf_of(client.get("/login").text)
    form = {"username": username, "password": password, "csrf_token": token}
    response = client.post("/login", data=form, follow_redirects=False)
    assert response.status_code == 401 and "Wrong user name or password." in response.text
    assert 'action="/login"' in response.text and PASSWORD not in response.text
    assert client.get("/dashboard", follow_redirects=False).status_code == 303


def test_login_goes_to_next_and_logout_needs_csrf(client, manager):
    response = log_in(client, manager, next_path="/dashboard/studies/new")
    assert response.status_code == 303 and response.headers["location"] == "/dashboard/studies/new"
    page = client.get("/dashboard")
    assert page.status_code == 200 and "alice" in page.text
    assert client.post("/logout", follow_redirects=False).status_code == 403
    response = client.post("/logout", data={"csrf_token": csrf_of(page.text)}, follow_redirects=False)
    assert response.status_code == 303 and response.headers["location"] == "/login"
    assert client.get("/dashboard", follow_redirects=False).status_code == 303


@pytest.mark.parametrize(
    "target", ["//evil.example/x", "https://evil.example/", "/\\evil.example", "javascript:alert(1)", "dashboard"]
)
def test_next_never_leaves_the_site(client, manager, target):
    assert f'value="{target}"' not in client.get("/login", params={"next": target}).text
    response = log_in(client, manager, next_path=target)
    assert response.status_code == 303 and response.headers["location"] == "/dashboard"


def test_dashboard_pages_have_no_inline_script_or_style(client, csrf):
    new_study(client, csrf)
    for path in ("/login", "/dashboard", "/dashboard/studies/new", "/dashboard/studies/1"):
        html = client.get(path).text
        assert "<script>" not in html and "style=" not in html and not re.search(r"\son[a-z]+=", html)
        assert "script-src 'self'" in client.get(path).headers["content-security-policy"]


# ---- studies and links --------------------------------------------------------------------------


def test_a_form_post_without_csrf_token_is_403(client, csrf):
    response = client.post("/dashboard/studies/new", data=STUDY_FORM)
    assert response.status_code == 403
    response = client.post("/dashboard/studies/1/links", data={"count": "2", "csrf_token": "forged"})
    assert response.status_code == 403
    assert "pilot" not in client.get("/dashboard").text


def test_creating_a_study_shows_its_links_once_with_a_csv_download(client, csrf, manager):
    response = new_study(client, csrf)
    assert response.status_code == 201 and response.headers["cache-control"] == "no-store"
    links = links_of(response.text)
    assert len(links) == 5 and all(link.startswith("http://testserver/s/") for link in links)
    assert "shown only once" in response.text and 'id="copy-links"' in response.text
    assert 'src="/static/dashboard.js"' in response.text
    href = re.search(r'<a id="download-csv" [^>]*href="([^"]+)" download="study-1-links.csv"', response.text)
    assert href and href.group(1).startswith("data:text/csv;charset=utf-8,")
    rows = list(csv.DictReader(io.StringIO(unquote(href.group(1).split(",", 1)[1]))))
    assert [row["url"] for row in rows] == links and list(rows[0]) == ["session_id", "algorithm", "url"]
    # balanced assignment: 2 algorithms x 5 links -> 3 / 2, in the chosen order
    assert [row["algorithm"] for row in rows] == ["jpal", "parenting", "jpal", "parenting", "jpal"]
    with manager.session_factory() as db:
        stored = db.scalars(select(ParticipantSession).order_by(ParticipantSession.id)).all()
    assert Counter(s.algorithm for s in stored) == {"jpal": 3, "parenting": 2}
    assert [str(s.id) for s in stored] == [row["session_id"] for row in rows]
    # the links work, and the study page never shows them again
    assert client.get(f"/api/sessions/{token_of(links[0])}").json()["algorithm"] == "jpal"
    study_page = client.get("/dashboard/studies/1")
    assert study_page.status_code == 200 and not any(token_of(link) in study_page.text for link in links)
    assert "jpal, parenting" in study_page.text and "p_BTFQ 0.95" in study_page.text
    index = client.get("/dashboard").text
    assert 'href="/dashboard/studies/1">pilot</a>' in index and '<td class="num">5</td>' in index


def test_more_links_from_the_study_page_continue_the_rotation(client, csrf):
    new_study(client, csrf, links="3")
    response = client.post("/dashboard/studies/1/links", data={"count": "3", "csrf_token": csrf})
    assert response.status_code == 201 and len(links_of(response.text)) == 3
    algorithms = re.findall(r'<td class="num">\d+</td><td>([a-z-]+)</td>', response.text)
    assert algorithms == ["parenting", "jpal", "parenting"]
    bad = client.post("/dashboard/studies/1/links", data={"count": "1001", "csrf_token": csrf})
    assert bad.status_code == 422 and "1 to 1000" in bad.text
    assert client.post("/dashboard/studies/99/links", data={"count": "1", "csrf_token": csrf}).status_code == 404


@pytest.mark.parametrize(
    ("fields", "reason"),
    [
        ({"map_art": "#####\n#AWG#\n#####"}, "the goal G cannot be reached from A"),
        ({"map_art": "#####\n#A.G\n#####"}, "map rows must all have the same"),
        ({"map_art": "######\n#A.G?#\n######"}, "unknown map character"),
        ({"p_btfq": "1.5"}, "a probability must be within [0, 1], got 1.5"),
        ({"p_atfq": "-1"}, "a probability must be within [0, 1], got -1"),
        ({"completion_redirect_url": "javascript:alert(1)"}, "http:// or https://"),
        ({"links": "-1"}, "0 to 1000"),
        ({"algorithms": []}, "choose at least one algorithm"),
    ],
)
def test_invalid_study_input_gives_the_form_again_with_the_reason_and_the_values(client, csrf, fields, reason):
    response = new_study(client, csrf, name="kept name", description="kept <text>", **fields)
    assert response.status_code == 422 and reason in response.text
    assert 'value="kept name"' in response.text and "kept &lt;text&gt;</textarea>" in response.text
    assert "kept name" not in client.get("/dashboard").text


def test_a_duplicate_study_name_is_422(client, csrf):
    assert new_study(client, csrf, links="1").status_code == 201
    response = new_study(client, csrf, links="1")
    assert response.status_code == 422 and "already exists" in response.text


# ---- participant side ---------------------------------------------------------------------------


def test_url_params_are_stored_on_the_first_open_only(client, csrf, manager):
    links = links_of(new_study(client, csrf, links="1").text)
    params = {"PROLIFIC_PID": "abc123", "STUDY_ID": "st-1", "utm": "mail"}
    assert client.get(links[0], params=params).status_code == 200
    assert client.get(links[0], params={"PROLIFIC_PID": "someone-else"}).status_code == 200
    assert client.get(links[0]).status_code == 200
    with manager.session_factory() as db:
        stored = db.scalars(select(ParticipantSession)).one()
    assert stored.url_params == {"PROLIFIC_PID": "abc123", "STUDY_ID": "st-1"}
    monitor = client.get("/dashboard/api/studies/1/monitor").json()
    assert monitor["sessions"][0]["participant"] == "abc123"


def test_a_token_reads_only_its_own_session(client, manager):
    token_a = manager.create_session(algorithm="parenting", seed=1)[0]
    token_b = manager.create_session(algorithm="jpal", seed=2)[0]
    client.post(f"/api/sessions/{token_b}/answers", json={"seq": 0, "kind": "episode_gate", "response_ms": 5})
    state_a = client.get(f"/api/sessions/{token_a}").json()
    state_b = client.get(f"/api/sessions/{token_b}").json()
    assert state_a["algorithm"] == "parenting" and state_a["query"]["seq"] == 0
    assert state_b["algorithm"] == "jpal" and state_b["query"]["seq"] == 1
    assert client.get(f"/api/sessions/{'Z' * 32}").status_code == 404
    assert client.get(f"/s/{'Z' * 32}").status_code == 404


def test_a_finished_session_offers_the_completion_redirect_with_its_code(client, csrf):
    form = {"algorithms": ["jpal-ha"], "links": "1", "completion_redirect_url": "https://example.org/done?s=1"}
    links = links_of(new_study(client, csrf, **form).text)
    assert client.get(f"/api/sessions/{token_of(links[0])}").json()["completion_url"] is None
    state = play(links[0], client=client).state
    assert state["status"] == "finished"
    assert state["completion_url"] == f"https://example.org/done?s=1&cc={state['completion_code']}"
    assert client.get(f"/api/sessions/{token_of(links[0])}").json()["completion_url"] == state["completion_url"]


# ---- live monitor -------------------------------------------------------------------------------


def test_the_monitor_reflects_sessions_played_by_the_bot(client, csrf):
    links = links_of(new_study(client, csrf, algorithms=["jpal-ha"], links="3").text)
    finished = play(links[0], client=client).state
    running = play(links[1], client=client, max_answers=12).state
    rows = client.get("/dashboard/api/studies/1/monitor").json()["sessions"]
    assert [row["status"] for row in rows] == ["finished", "running", "created"]
    for row, state in zip(rows, (finished, running), strict=False):
        assert row["algorithm"] == "jpal-ha" and row["episode"] == state["episode"] > 0
        assert row["steps"] == state["total_steps"] > 0 and row["deaths"] == state["deaths"]
        assert row["questions_answered"] == state["questions_answered"] > 0 and row["misses"] == state["misses"]
        assert row["active_seconds"] >= 0 and row["idle"] is False and row["excluded"] is False
    assert rows[0]["deaths"] == finished["counters"]["deaths"] and rows[0]["steps"] == finished["counters"]["steps"]
    assert rows[2]["steps"] == 0 and rows[2]["episode"] == 1 and rows[2]["last_activity_at"] is None
    page = client.get("/dashboard/studies/1").text
    assert 'id="monitor-rows"' in page and f'data-session="{rows[1]["id"]}"' in page
    assert 'src="/static/monitor.js"' in page


def test_the_monitor_stream_sends_snapshots_as_server_sent_events(client, csrf):
    new_study(client, csrf, links="2")
    with client.stream("GET", "/dashboard/api/studies/1/monitor/stream") as response:
        assert response.status_code == 200
        assert response.headers["content-type"].startswith("text/event-stream")
        received = b""
        for chunk in response.iter_bytes():
            received += chunk
            if b"\n\n" in received.split(b"data: ", 1)[-1] or len(received) > 100_000:
                break
    data = next(line for line in received.decode().split("\n") if line.startswith("data: "))
    snapshot = json.loads(data.removeprefix("data: "))
    assert snapshot["study_id"] == 1 and len(snapshot["sessions"]) == 2
    assert client.get("/dashboard/api/studies/99/monitor/stream").status_code == 404


def test_sessions_can_be_excluded_and_abandoned(client, csrf, manager):
    links = links_of(new_study(client, csrf, links="2").text)
    first, second = (row["id"] for row in client.get("/dashboard/api/studies/1/monitor").json()["sessions"])
    as_json = {"Accept": "application/json", "X-CSRF-Token": csrf}
    assert client.post(f"/dashboard/sessions/{first}/exclude").status_code == 403
    assert client.post(f"/dashboard/sessions/{first}/exclude", headers=as_json).json()["excluded"] is True
    reply = client.post(f"/dashboard/sessions/{second}/abandon", data={"csrf_token": csrf}, follow_redirects=False)
    assert reply.status_code == 303 and reply.headers["location"] == "/dashboard/studies/1"
    rows = client.get("/dashboard/api/studies/1/monitor").json()["sessions"]
    assert [(r["excluded"], r["status"]) for r in rows] == [(True, "created"), (False, "abandoned")]
    gate = {"seq": 0, "kind": "episode_gate", "response_ms": 5}
    assert client.post(f"/api/sessions/{token_of(links[1])}/answers", json=gate).status_code == 409
    assert client.post(f"/dashboard/sessions/{first}/include", headers=as_json).json()["excluded"] is False
    assert client.post("/dashboard/sessions/999/abandon", headers=as_json).status_code == 404


def test_a_finished_session_cannot_be_abandoned(client, csrf):
    links = links_of(new_study(client, csrf, algorithms=["jpal-ha"], links="1").text)
    play(links[0], client=client)
    as_json = {"Accept": "application/json", "X-CSRF-Token": csrf}
    response = client.post("/dashboard/sessions/1/abandon", headers=as_json)
    assert response.status_code == 409 and "finished" in response.json()["detail"]
