"""Security hardening: body size limit, unreadable bodies, login rate limit, cookies, CORS,
security headers, autoescaping, token storage, checkpoint loading and CSRF on every form."""

from __future__ import annotations

import ast
import asyncio
import re
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime, timedelta
from pathlib import Path

import pytest
from fastapi.routing import APIRoute
from fastapi.testclient import TestClient
from sqlalchemy import select, text

from app.config import Settings
from app.db.engine import make_engine, make_session_factory
from app.db.models import LoginFailure, Study
from app.services.accounts.login_limits import LoginRateLimiter
from app.services.accounts.users import create_user
from app.services.participant import SessionManager, hash_token
from app.services.simulation.bot import play
from app.web.app import create_app
from app.web.limits import MAX_BODY_BYTES, BodySizeLimit
from tests.web.login_helpers import log_in_as

APP_DIR = Path(__file__).resolve().parents[2] / "app"
PASSWORD = "correct horse battery"
STATE_CHANGING = {"POST", "PUT", "PATCH", "DELETE"}


class FakeClock:
    """UTC time that only moves when a test says so (``clock.now += seconds``)."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> datetime:
        return datetime(2026, 1, 1, tzinfo=UTC) + timedelta(seconds=self.now)


@pytest.fixture
def token(manager) -> str:
    return manager.create_session(algorithm="jpal-ha", seed=7)[0]


@pytest.fixture
def clock(client) -> FakeClock:
    fake = FakeClock()
    client.app.state.login_limiter = LoginRateLimiter(client.app.state.session_factory, clock=fake)
    return fake


@pytest.fixture
def account(manager) -> str:
    create_user(manager.session_factory, "alice", PASSWORD)
    return "alice"


def csrf_from_login_page(client: TestClient) -> str:
    page = client.get("/login")
    match = re.search(r'name="csrf_token" value="([^"]+)"', page.text)
    assert match, page.text
    return match.group(1)


def attempt_login(client: TestClient, username: str, password: str):
    form = {"csrf_token": csrf_from_login_page(client), "username": username, "password": password}
    return client.post("/login", data=form, follow_redirects=False)


def one_line_detail(response) -> str:
    detail = response.json()["detail"]
    assert isinstance(detail, str) and "\n" not in detail and detail
    return detail


# --- request body size ---------------------------------------------------------------------


def test_a_json_body_over_64_kib_is_413_with_a_one_line_message(client, token):
    body = {"seq": 0, "kind": "episode_gate", "response_ms": 5, "padding": "x" * MAX_BODY_BYTES}
    response = client.post(f"/api/sessions/{token}/answers", json=body)
    assert response.status_code == 413 and "64 KiB" in one_line_detail(response)


def test_a_form_over_64_kib_is_413(client):
    response = client.post("/login", data={"csrf_token": "x", "username": "u" * (MAX_BODY_BYTES + 1)})
    assert response.status_code == 413 and one_line_detail(response)


def test_a_streamed_body_without_content_length_is_cut_off_at_64_kib(client, token):
    def chunks():
        for _ in range(5):
            yield b" " * (16 * 1024)

    response = client.post(
        f"/api/sessions/{token}/answers", content=chunks(), headers={"content-type": "application/json"}
    )
    assert "content-length" not in response.request.headers
    assert response.status_code == 413 and one_line_detail(response)


def test_a_body_under_the_limit_still_works(client, token):
    body = {"seq": 0, "kind": "episode_gate", "response_ms": 5}
    assert client.post(f"/api/sessions/{token}/answers", json=body).status_code == 200


def run_asgi(app, chunks: list[bytes], headers: list[tuple[bytes, bytes]]) -> list[dict]:
    """Drive an ASGI app with a body sent in ``chunks``; returns the messages it sent."""
    messages = [{"type": "http.request", "body": c, "more_body": i < len(chunks) - 1} for i, c in enumerate(chunks)]
    sent: list[dict] = []

    async def receive() -> dict:
        return messages.pop(0) if messages else {"type": "http.disconnect"}

    async def send(message: dict) -> None:
        sent.append(message)

    scope = {"type": "http", "method": "POST", "path": "/", "headers": headers}
    # A thread of its own: the browser tests' Playwright keeps an event loop in this one.
    with ThreadPoolExecutor(max_workers=1) as pool:
        pool.submit(asyncio.run, app(scope, receive, send)).result()
    return sent


async def reads_everything_then_answers_200(scope, receive, send) -> None:
    try:
        while (await receive()).get("more_body"):
            pass
    except Exception:  # an app that swallows the error and answers anyway
        pass
    await send({"type": "http.response.start", "status": 200, "headers": []})
    await send({"type": "http.response.body", "body": b"ok"})


def test_the_middleware_stops_a_chunked_body_as_it_grows_and_replaces_the_apps_answer():
    limited = BodySizeLimit(reads_everything_then_answers_200, max_bytes=100)
    sent = run_asgi(limited, [b"a" * 60, b"b" * 60, b"c" * 60], [])
    assert [m["type"] for m in sent] == ["http.response.start", "http.response.body"]
    assert sent[0]["status"] == 413 and b"too large" in sent[1]["body"]
    small = run_asgi(limited, [b"a" * 50, b"b" * 50], [])
    assert small[0]["status"] == 200


def test_the_middleware_refuses_a_declared_length_before_reading():
    limited = BodySizeLimit(reads_everything_then_answers_200, max_bytes=100)
    sent = run_asgi(limited, [b""], [(b"content-length", b"101")])
    assert sent[0]["status"] == 413


# --- unreadable bodies ---------------------------------------------------------------------


@pytest.mark.parametrize("raw", [b"\xff\xfe\x00\x01garbage", b'{"seq": 0,', b"\x80\x81", b"not json"])
def test_non_utf8_or_invalid_json_answers_are_422_with_a_one_line_message(client, token, raw):
    response = client.post(f"/api/sessions/{token}/answers", content=raw, headers={"content-type": "application/json"})
    assert response.status_code == 422 and one_line_detail(response)


# --- login rate limit ----------------------------------------------------------------------


def test_the_sixth_failed_login_within_a_minute_is_429_even_with_the_right_password(client, clock, account):
    for _ in range(5):
        assert attempt_login(client, account, "wrong password").status_code == 401
    refused = attempt_login(client, account, PASSWORD)
    assert refused.status_code == 429
    assert 1 <= int(refused.headers["Retry-After"]) <= 60
    assert "Too many failed logins" in refused.text
    clock.now += 61
    assert attempt_login(client, account, PASSWORD).status_code == 303


def test_failed_logins_for_other_names_from_the_same_address_do_not_lock_an_account(client, clock, account):
    # Limited per (name, address) pair: everyone behind one proxy shares its address (issue 14).
    for number in range(5):
        assert attempt_login(client, f"nobody{number}", "wrong password").status_code == 401
    assert attempt_login(client, account, PASSWORD).status_code == 303


def test_a_successful_login_does_not_count(client, clock, account):
    for _ in range(4):
        assert attempt_login(client, account, "wrong password").status_code == 401
    for _ in range(3):
        assert attempt_login(client, account, PASSWORD).status_code == 303
    assert attempt_login(client, account, "wrong password").status_code == 401
    assert attempt_login(client, account, PASSWORD).status_code == 429


def test_the_window_slides_and_old_failures_are_pruned(manager):
    clock = FakeClock()
    limiter = LoginRateLimiter(
        manager.session_factory, max_failures=5, window_seconds=60, clock=clock, name_window_seconds=60
    )  # failures are kept for the longer of both windows
    keys = ["user:alice"]
    assert limiter.start(keys).retry_after is None  # each attempt counts as failed unless it succeeds
    clock.now += 30
    for _ in range(4):
        assert limiter.start(keys).retry_after is None
    assert limiter.start(keys).retry_after == 30
    clock.now += 29.5
    assert limiter.start(keys).retry_after == 1
    clock.now += 0.5  # the first failure leaves the window
    assert limiter.start(["user:bob"]).retry_after is None
    assert limiter.start(keys).retry_after is None  # counted: 5 in the window again
    assert limiter.start(keys).retry_after == 30
    with manager.session_factory() as db:  # the failure that left the window is gone
        assert len(db.scalars(select(LoginFailure)).all()) == 6


def test_failures_are_stored_as_hashes_and_a_success_removes_its_own(manager):
    limiter = LoginRateLimiter(manager.session_factory, clock=FakeClock())
    limiter.start(["user:alice"])
    limiter.succeeded(limiter.start(["user:my secret password"]))
    with manager.session_factory() as db:
        rows = db.scalars(select(LoginFailure)).all()
    assert len(rows) == 1 and "alice" not in rows[0].key_hash and len(rows[0].key_hash) == 64


@pytest.fixture
def second_worker(database_url, tmp_path):
    """Another server process's app on the same database (its own engine, cache and limiter)."""
    engine = make_engine(database_url)
    settings = Settings(data_dir=tmp_path, base_url="http://testserver")  # the same cookie secret
    with TestClient(create_app(settings, SessionManager(make_session_factory(engine)))) as other:
        yield other
    engine.dispose()


def test_failed_logins_on_one_worker_count_on_the_other(client, second_worker, account):
    for number in range(5):
        worker = (client, second_worker)[number % 2]
        assert attempt_login(worker, account, "wrong password").status_code == 401
    assert attempt_login(client, account, PASSWORD).status_code == 429
    assert attempt_login(second_worker, account, PASSWORD).status_code == 429


def test_concurrent_failed_logins_on_two_workers_get_five_password_checks_in_all(client, second_worker, account):
    forms = [(worker, csrf_from_login_page(worker)) for worker in (client, second_worker)]

    def attempt(number: int) -> int:
        worker, csrf = forms[number % 2]
        form = {"csrf_token": csrf, "username": account, "password": "wrong password"}
        return worker.post("/login", data=form, follow_redirects=False).status_code

    with ThreadPoolExecutor(max_workers=6) as pool:
        statuses = sorted(pool.map(attempt, range(12)))
    assert statuses == [401] * 5 + [429] * 7


# --- cookies -------------------------------------------------------------------------------


def login_cookie(client: TestClient, username: str) -> str:
    response = attempt_login(client, username, PASSWORD)
    assert response.status_code == 303
    cookie = response.headers["set-cookie"]
    assert cookie.startswith("jpal_session=")
    return cookie.lower()


def test_the_session_cookie_is_httponly_and_samesite_lax_and_not_secure_on_http(client, account):
    cookie = login_cookie(client, account)
    assert "httponly" in cookie and "samesite=lax" in cookie and "secure" not in cookie


def test_the_session_cookie_is_secure_when_the_base_url_is_https(manager, tmp_path, account):
    settings = Settings(data_dir=tmp_path, base_url="https://lab.example")
    with TestClient(create_app(settings, manager), base_url="https://testserver") as https_client:
        cookie = login_cookie(https_client, account)
    assert "httponly" in cookie and "samesite=lax" in cookie and "; secure" in cookie


# --- CORS, headers, escaping ---------------------------------------------------------------


def test_no_cross_origin_access_is_granted(client, token):
    evil = {"Origin": "https://evil.example"}
    assert "access-control-allow-origin" not in client.get(f"/api/sessions/{token}", headers=evil).headers
    preflight = client.options(
        f"/api/sessions/{token}/answers", headers={**evil, "Access-Control-Request-Method": "POST"}
    )
    assert "access-control-allow-origin" not in preflight.headers


def test_security_headers_on_every_html_page_and_the_404s(client, manager, token):
    log_in_as(client)
    with manager.session_factory() as db:
        study_id = db.scalars(select(Study.id)).one()
    urls = [
        f"/s/{token}",
        "/login",
        "/dashboard",
        "/dashboard/studies/new",
        f"/dashboard/studies/{study_id}",
        "/dashboard/simulations",
        "/dashboard/analysis",
        "/no/such/page",
        f"/s/{'A' * 32}",
    ]
    for url in urls:
        response = client.get(url)
        assert response.status_code in (200, 404), url
        if response.status_code == 200:
            assert response.headers["content-type"].startswith("text/html"), url
        csp = response.headers["content-security-policy"]
        script_src = re.search(r"script-src([^;]*)", csp)
        assert script_src and "'unsafe-inline'" not in script_src.group(1), url
        assert "frame-ancestors 'none'" in csp, url
        assert response.headers["x-content-type-options"] == "nosniff", url
        assert response.headers["referrer-policy"], url


def test_a_study_name_is_escaped_on_the_dashboard(client, manager):
    manager.create_session(study_name="<script>alert(1)</script>", algorithm="jpal", seed=1)
    log_in_as(client)
    page = client.get("/dashboard")
    assert page.status_code == 200
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in page.text and "<script>alert(1)" not in page.text


# --- stored secrets ------------------------------------------------------------------------


@pytest.mark.sqlite_only("reads the SQLite file's bytes (the PostgreSQL variant reads every row)")
def test_the_database_file_never_holds_a_participant_token(client, manager, tmp_path):
    token, _ = manager.create_session(algorithm="parenting", seed=3)
    assert play(f"http://testserver/s/{token}", client=client).state["status"] == "finished"
    stored = b"".join(path.read_bytes() for path in sorted(tmp_path.glob("test.sqlite3*")))
    assert hash_token(token).encode("ascii") in stored  # the right file: its hash is there
    assert token.encode("ascii") not in stored


@pytest.mark.postgres("reads every row of every table as text")
def test_no_table_holds_a_participant_token(client, manager):
    token, _ = manager.create_session(algorithm="parenting", seed=3)
    assert play(f"http://testserver/s/{token}", client=client).state["status"] == "finished"
    with manager.session_factory() as db:
        tables = db.scalars(text("SELECT tablename FROM pg_tables WHERE schemaname = current_schema()")).all()
        rows = [row for table in tables for row in db.scalars(text(f'SELECT t::text FROM "{table}" AS t'))]
    assert {"participant_sessions", "session_events"} <= set(tables)
    stored = "\n".join(rows)
    assert hash_token(token) in stored  # the right database: its hash is there
    assert token not in stored


def unsafe_torch_loads(source: str) -> list[int]:
    """Lines of ``torch.load(...)`` calls that do not pass ``weights_only=True``."""
    bad = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.Call):
            continue
        func = node.func
        if isinstance(func, ast.Attribute) and func.attr == "load" and getattr(func.value, "id", None) == "torch":
            safe = any(
                k.arg == "weights_only" and isinstance(k.value, ast.Constant) and k.value.value is True
                for k in node.keywords
            )
            if not safe:
                bad.append(node.lineno)
    return bad


def test_the_torch_load_checker_catches_an_unsafe_call():
    assert unsafe_torch_loads("import torch\ntorch.load('x.pt')\ntorch.load(f, weights_only=False)\n") == [2, 3]
    assert unsafe_torch_loads("import torch\ntorch.load('x.pt', weights_only=True)\n") == []


def test_every_torch_load_in_app_passes_weights_only_true():
    offenders = []
    for path in sorted(APP_DIR.rglob("*.py")):
        source = path.read_text(encoding="utf-8")
        if "torch.load(" in source:
            offenders += [f"{path.relative_to(APP_DIR)}:{line}" for line in unsafe_torch_loads(source)]
    assert offenders == []


# --- CSRF ----------------------------------------------------------------------------------


def api_routes(routes, prefix: str = ""):
    """(path, methods) of every APIRoute, also inside included routers (FastAPI >= 0.168 keeps
    an included router as one entry of ``app.routes``)."""
    for route in routes:
        included = getattr(route, "original_router", None)
        if included is not None:
            yield from api_routes(included.routes, prefix + route.include_context.prefix)
        elif isinstance(route, APIRoute):
            yield prefix + route.path, route.methods


def state_changing_dashboard_routes(app) -> list[tuple[str, str]]:
    routes = []
    for path, methods in api_routes(app.routes):
        if path.startswith("/dashboard") or path == "/logout":
            routes += [(method, re.sub(r"\{[^}]+\}", "1", path)) for method in sorted(methods & STATE_CHANGING)]
    return routes


def test_every_state_changing_dashboard_route_refuses_a_request_without_csrf_token(client, manager):
    manager.create_session(algorithm="jpal", seed=1)  # study 1 and session 1 exist
    log_in_as(client)
    routes = state_changing_dashboard_routes(client.app)
    assert ("POST", "/dashboard/studies/new") in routes and ("POST", "/logout") in routes
    for method, path in routes:
        for body in ({}, {"name": "x", "count": "1"}):
            response = client.request(method, path, data=body, follow_redirects=False)
            assert response.status_code == 403, (method, path, response.status_code)
