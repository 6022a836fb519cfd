"""The nine findings of the second security review (issue 14), each from its reproduction:
revocable dashboard sessions, a login limit that cannot lock the real user out, refused answers
capped per question and answers rate-limited per session, links and redirects never from the
Host header, headers on every response, ``no-store`` on sensitive pages, owner-only files and
strict answer types. (``--forwarded-allow-ips`` is checked against a real server in
tests/e2e/test_forwarded_headers.py.)"""

from __future__ import annotations

import logging
import re
import stat
from datetime import timedelta

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select, update

from app.config import Settings
from app.core.oracle import SimulatedHuman
from app.db.models import DashboardSession, SessionEvent, Study
from app.services.accounts import users as accounts
from app.services.accounts.login_limits import LoginRateLimiter
from app.services.participant.answer_limits import RateLimitedAnswers
from app.services.participant.wire import query_from_json
from app.web.app import create_app
from app.web.limits import MAX_BODY_BYTES
from tests.web.test_security import FakeClock

PASSWORD = "correct horse battery"


@pytest.fixture
def alice(manager) -> str:
    accounts.create_user(manager.session_factory, "alice", PASSWORD, role="experimenter")
    return "alice"


def login_csrf(client: TestClient) -> str:
    match = re.search(r'name="csrf_token" value="([^"]+)"', client.get("/login").text)
    assert match
    return match.group(1)


def log_in(client: TestClient, username: str, password: str = PASSWORD, address: str | None = None):
    form = {"csrf_token": login_csrf(client), "username": username, "password": password}
    return client.post("/login", data=form, follow_redirects=False)


def copied_client(client: TestClient) -> TestClient:
    """Another browser holding a copy of ``client``'s cookie (as an attacker who copied it)."""
    other = TestClient(client.app)
    other.cookies.set("jpal_session", client.cookies["jpal_session"])
    return other


# --- 1. dashboard sessions are kept on the server and can be revoked ------------------------


def test_a_cookie_copied_before_logout_no_longer_opens_the_dashboard(client, alice):
    assert log_in(client, alice).status_code == 303
    thief = copied_client(client)
    assert thief.get("/dashboard", follow_redirects=False).status_code == 200
    csrf = re.search(r'name="csrf_token" value="([^"]+)"', client.get("/dashboard").text)
    assert csrf
    assert client.post("/logout", data={"csrf_token": csrf.group(1)}, follow_redirects=False).status_code == 303
    refused = thief.get("/dashboard", follow_redirects=False)
    assert refused.status_code == 303 and refused.headers["location"].startswith("/login")
    assert thief.get("/dashboard/api/studies/1/monitor").status_code == 401


def test_a_password_reset_and_disabling_end_every_session_of_the_account(client, manager, alice):
    assert log_in(client, alice).status_code == 303
    accounts.reset_password(manager.session_factory, alice, "another good password")
    assert client.get("/dashboard", follow_redirects=False).status_code == 303
    assert log_in(client, alice, "another good password").status_code == 303
    assert client.get("/dashboard", follow_redirects=False).status_code == 200
    accounts.disable_user(manager.session_factory, alice)
    assert client.get("/dashboard", follow_redirects=False).status_code == 303
    assert log_in(client, alice, "another good password").status_code == 401  # disabled: no login


def test_an_idle_session_and_an_old_one_expire(client, manager, alice):
    from app.services.accounts.dashboard_sessions import ABSOLUTE_TIMEOUT, IDLE_TIMEOUT

    assert log_in(client, alice).status_code == 303
    with manager.session_factory() as db, db.begin():
        row = db.scalars(select(DashboardSession)).one()
        row.last_seen_at = row.last_seen_at - IDLE_TIMEOUT - timedelta(seconds=1)
    assert client.get("/dashboard", follow_redirects=False).status_code == 303
    assert log_in(client, alice).status_code == 303
    with manager.session_factory() as db, db.begin():
        newest = db.scalars(select(DashboardSession).order_by(DashboardSession.id.desc())).first()
        assert newest is not None
        newest.created_at = newest.created_at - ABSOLUTE_TIMEOUT - timedelta(seconds=1)
    assert client.get("/dashboard", follow_redirects=False).status_code == 303  # though just used


def test_using_a_session_touches_it(client, manager, alice):
    assert log_in(client, alice).status_code == 303
    with manager.session_factory() as db, db.begin():
        row = db.scalars(select(DashboardSession)).one()
        row.last_seen_at = before = row.last_seen_at - timedelta(minutes=30)
    assert client.get("/dashboard", follow_redirects=False).status_code == 200
    with manager.session_factory() as db:
        seen = db.scalars(select(DashboardSession)).one().last_seen_at
    assert seen.replace(tzinfo=None) > before.replace(tzinfo=None)


# --- 2. the login limit slows attackers without locking the user out ------------------------


@pytest.fixture
def limiter(client) -> LoginRateLimiter:
    delays: list[float] = []

    async def record(seconds: float) -> None:
        delays.append(seconds)

    fake = FakeClock()
    limited = LoginRateLimiter(client.app.state.session_factory, clock=fake, sleep=record)
    client.app.state.login_limiter = limited
    limited.delays = delays  # type: ignore[attr-defined]
    return limited


def from_address(client: TestClient, address: str) -> TestClient:
    other = TestClient(client.app, client=(address, 50000))
    return other


def test_wrong_passwords_from_one_address_do_not_lock_out_the_right_password_from_another(
    client, alice, limiter, caplog
):
    attacker = from_address(client, "203.0.113.9")
    statuses = [log_in(attacker, alice, "wrong password").status_code for _ in range(20)]
    assert statuses[:5] == [401] * 5 and set(statuses[5:]) == {429}  # the pair backs off
    with caplog.at_level(logging.WARNING, logger="app.services.accounts.login_limits"):
        user = from_address(client, "198.51.100.7")
        assert log_in(user, alice).status_code == 303
    assert user.get("/dashboard", follow_redirects=False).status_code == 200
    assert limiter.delays and limiter.delays[-1] > 0  # slowed down, not refused
    assert any("under attack" in record.getMessage() for record in caplog.records)


def test_the_per_name_delay_grows_exponentially_and_is_capped(client, alice, limiter):
    for index in range(60):
        log_in(from_address(client, f"203.0.113.{index + 1}"), alice, "wrong password")
    delays = limiter.delays
    assert len(delays) >= 3 and delays == sorted(delays)
    assert delays[-1] <= limiter.max_delay
    assert delays[-1] >= 4 * delays[0]


def test_the_pair_back_off_is_short(client, alice, limiter):
    attacker = from_address(client, "203.0.113.9")
    for _ in range(6):
        log_in(attacker, alice, "wrong password")
    refused = log_in(attacker, alice)
    assert refused.status_code == 429 and int(refused.headers["retry-after"]) <= 60
    limiter.clock.now += 61  # type: ignore[attr-defined]
    assert log_in(attacker, alice).status_code == 303


# --- 4. refused answers: capped per question, and a rate limit per session --------------------


def wrong_answer(client: TestClient, token: str) -> dict:
    """A wrong answer to the session's pending question (after its first episode gate)."""
    state = client.get(f"/api/sessions/{token}").json()
    if state["query"]["kind"] == "episode_gate":
        gate = {"seq": state["query"]["seq"], "kind": "episode_gate", "response_ms": 5}
        assert client.post(f"/api/sessions/{token}/answers", json=gate).status_code == 200
        state = client.get(f"/api/sessions/{token}").json()
    pending = state["query"]
    assert pending["kind"] == "justified_pair", pending  # jpal-ha's first question
    right = SimulatedHuman().answer(query_from_json(pending))
    return {
        "seq": pending["seq"],
        "kind": "justified_pair",
        "preference": "first",
        "warning": not right.warning,
        "response_ms": 12,
    }


def refused_rows(manager, token_session_id: int) -> int:
    with manager.session_factory() as db:
        return db.scalar(
            select(func.count())
            .select_from(SessionEvent)
            .where(SessionEvent.session_id == token_session_id, SessionEvent.event_type == "answer_refused")
        )


def test_refusals_past_the_cap_are_counted_but_store_no_more_rows(client, manager):
    token, session_id = manager.create_session(algorithm="jpal-ha", seed=7, answer_check="retry")
    with manager.session_factory() as db, db.begin():
        db.execute(update(Study).values(max_refusals_per_question=3))
    manager.rate_limit = RateLimitedAnswers(per_second=1000, burst=1000)
    replies = [client.post(f"/api/sessions/{token}/answers", json=wrong_answer(client, token)) for _ in range(6)]
    assert [reply.status_code for reply in replies] == [200] * 6, replies[-1].text
    assert all(reply.json()["accepted"] is False for reply in replies)
    assert refused_rows(manager, session_id) == 3
    assert replies[-1].json()["state"]["misses"] == 6
    assert "experimenter" in replies[-1].json()["message"]
    assert "experimenter" not in replies[0].json()["message"]


def test_refusals_past_the_cap_write_one_log_line_then_none(client, manager, caplog):
    token, _session_id = manager.create_session(algorithm="jpal-ha", seed=7, answer_check="retry")
    with manager.session_factory() as db, db.begin():
        db.execute(update(Study).values(max_refusals_per_question=3))
    manager.rate_limit = RateLimitedAnswers(per_second=1000, burst=1000)
    with caplog.at_level(logging.INFO, logger="jpal.events"):
        for _ in range(8):
            client.post(f"/api/sessions/{token}/answers", json=wrong_answer(client, token))
    kinds = [getattr(record, "event", None) for record in caplog.records if record.name == "jpal.events"]
    refusals = [kind for kind in kinds if kind in ("answer_refused", "refusal_cap_reached")]
    assert refusals == ["answer_refused", "answer_refused", "refusal_cap_reached"]


def test_the_default_cap_is_20_per_question(manager):
    manager.create_session(study_name="capped", seed=1)
    with manager.session_factory() as db:
        assert db.scalars(select(Study.max_refusals_per_question)).one() == 20


def test_answers_faster_than_a_human_get_429(client, manager):
    token, _ = manager.create_session(algorithm="jpal-ha", seed=7, answer_check="retry")
    wrong = wrong_answer(client, token)  # after the first episode gate
    manager.rate_limit = RateLimitedAnswers(per_second=0.5, burst=3)
    statuses = [client.post(f"/api/sessions/{token}/answers", json=wrong).status_code for _ in range(5)]
    assert statuses[:3] == [200] * 3 and statuses[3:] == [429, 429]
    refused = client.post(f"/api/sessions/{token}/answers", json=wrong)
    assert refused.headers.get("retry-after") and "too fast" in refused.json()["detail"]


# --- 5. links and redirects never from the Host header ----------------------------------------


def test_dashboard_links_use_the_configured_base_url_not_the_host_header(manager, tmp_path):
    settings = Settings(data_dir=tmp_path, base_url="https://lab.example.org")
    with TestClient(create_app(settings, manager), base_url="https://evil.example") as client:
        links = _experimenter_links(client)
        assert client.get("/dashboard").request.headers["host"] == "evil.example"
    assert links and all(link.startswith("https://lab.example.org/s/") for link in links)


def test_without_a_base_url_links_use_the_address_the_server_serves_on(manager, tmp_path):
    settings = Settings(data_dir=tmp_path)  # as `jpal serve` without JPAL_BASE_URL
    with TestClient(create_app(settings, manager), base_url="http://evil.example") as client:
        links = _experimenter_links(client)
    assert links and all(link.startswith(f"{settings.base_url.rstrip('/')}/s/") for link in links)


def _experimenter_links(client: TestClient) -> list[str]:
    from tests.web.login_helpers import log_in_as

    csrf = log_in_as(client)
    form = {"csrf_token": csrf, "name": "host header study", "algorithms": "jpal-ha", "links": "2"}
    page = client.post("/dashboard/studies/new", data=form)
    assert page.status_code == 201, page.text
    return re.findall(r"https?://[^\s\"<]+/s/[A-Za-z0-9_-]+", page.text)


def test_the_trailing_slash_redirect_is_relative(client):
    client.headers["host"] = "evil.example"
    response = client.get("/dashboard/", follow_redirects=False)
    assert response.status_code in (307, 308)
    assert response.headers["location"] == "/dashboard"


# --- 6 and 7. headers on every response, no-store on the sensitive ones -----------------------


def test_a_413_carries_the_security_headers(client, manager):
    token, _ = manager.create_session(seed=3)
    response = client.post(
        f"/api/sessions/{token}/answers", content=b"x" * (MAX_BODY_BYTES + 1), headers={"content-type": "text/plain"}
    )
    assert response.status_code == 413
    for name in ("content-security-policy", "x-content-type-options", "referrer-policy", "x-frame-options"):
        assert name in response.headers, name
    assert response.headers["cache-control"] == "no-store"


def test_a_500_carries_the_security_headers(manager, tmp_path):
    app = create_app(Settings(data_dir=tmp_path), manager)

    def broken() -> None:
        raise RuntimeError("boom")

    app.add_api_route("/dashboard/broken", broken)
    with TestClient(app, raise_server_exceptions=False) as client:
        response = client.get("/dashboard/broken")
    assert response.status_code == 500
    assert response.headers["x-frame-options"] == "DENY" and response.headers["cache-control"] == "no-store"


def test_participant_and_dashboard_responses_are_no_store(client, manager):
    from tests.web.login_helpers import log_in_as

    token, _ = manager.create_session(seed=3)
    log_in_as(client)
    study_id = 1
    paths = [
        f"/s/{token}",
        f"/api/sessions/{token}",
        "/dashboard",
        f"/dashboard/studies/{study_id}",
        f"/dashboard/api/studies/{study_id}/monitor",
        "/login",
    ]
    for path in paths:
        response = client.get(path)
        assert response.status_code == 200, (path, response.status_code)
        assert response.headers.get("cache-control") == "no-store", path
    answer = {"seq": 0, "kind": "episode_gate", "response_ms": 5}
    assert client.post(f"/api/sessions/{token}/answers", json=answer).headers["cache-control"] == "no-store"
    assert "no-store" not in client.get("/static/participant.js").headers.get("cache-control", "")


# --- 8. files are owner-only --------------------------------------------------------------------


def test_a_new_sqlite_database_file_is_owner_only(tmp_path):
    from app.db.engine import make_engine
    from app.db.migrate import upgrade_to_head

    url = f"sqlite:///{tmp_path / 'fresh' / 'jpal.sqlite3'}"
    upgrade_to_head(url)
    make_engine(url).dispose()
    for path in (tmp_path / "fresh").iterdir():
        assert stat.S_IMODE(path.stat().st_mode) & 0o077 == 0, (path, oct(path.stat().st_mode))


def test_exports_are_written_owner_only(manager, tmp_path):
    from app.services.data.export import export_to_directory

    manager.create_session(seed=3)
    export_to_directory(manager.session_factory, tmp_path / "out")
    for path in (tmp_path / "out").iterdir():
        assert stat.S_IMODE(path.stat().st_mode) == 0o600, path


# --- 9. strict answer types ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "change",
    [{"seq": "0"}, {"seq": True}, {"warning": "yes"}, {"response_ms": "5"}, {"seq": 0.0}, {"preference_ms": "1"}],
)
def test_answers_of_the_wrong_json_type_are_422(client, manager, change):
    token, _ = manager.create_session(seed=3)
    body = {"seq": 0, "kind": "episode_gate", "response_ms": 5, **change}
    response = client.post(f"/api/sessions/{token}/answers", json=body)
    assert response.status_code == 422, response.text


def test_json_nested_too_deep_is_422(client, manager):
    token, _ = manager.create_session(seed=3)
    body = "[" * 5000 + "]" * 5000
    response = client.post(f"/api/sessions/{token}/answers", content=body, headers={"content-type": "application/json"})
    assert response.status_code == 422 and "detail" in response.json()
