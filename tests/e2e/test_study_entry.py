"""The study entry link end to end, against a real `jpal serve` and Debian's chromium: a
Prolific-style arrival walks the whole protocol with the keyboard (consent, instructions,
practice, a full JPAL-HA training, questionnaire, debrief) and is sent back to a local stand-in
for the platform with the right code and parameters; the same PID coming back mid-session resumes
at the same question; a decline lands on the study's screen-out URL; a quota-2 study shows "full"
to the third arrival; and a join flood on two workers creates exactly one balanced session per id.

The participant's walk is a list of steps (``PROTOCOL``), one per protocol page.
"""

from __future__ import annotations

import json
import threading
from collections import Counter
from collections.abc import Callable, Iterator
from http.server import BaseHTTPRequestHandler, HTTPServer
from urllib.parse import parse_qsl, urlsplit

import httpx
import pytest

from app.services.participant.protocol.spec import EXAMPLE_PROTOCOL, TLX_IDS
from benchmarks.join_load import algorithm_counts, flood
from tests.e2e.conftest import start_server
from tests.e2e.test_participant_browser import keys_for, token_of, wait_ready

PROLIFIC = {"PROLIFIC_PID": "60f1a2b3c4d5e6f7a8b9c0d1", "STUDY_ID": "study-42", "SESSION_ID": "sess-7"}
FIXED_CODE = "C1JPALHA"
SEED = 2315  # a JPAL-HA session of a few dozen questions (tests/e2e/test_participant_browser.py)


class Platform:
    """A tiny HTTP server standing in for the recruitment platform: records what it receives."""

    def __init__(self) -> None:
        received: list[str] = []
        self.received = received

        class Handler(BaseHTTPRequestHandler):
            def do_GET(self) -> None:
                received.append(self.path)
                self.send_response(200)
                self.send_header("Content-Type", "text/html")
                self.end_headers()
                self.wfile.write(b"<html><body><h1 id='platform'>Back on the platform</h1></body></html>")

            def log_message(self, *args: object) -> None:
                pass

        self._server = HTTPServer(("127.0.0.1", 0), Handler)
        self.base_url = f"http://127.0.0.1:{self._server.server_address[1]}"
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._server.shutdown()
        self._server.server_close()


@pytest.fixture
def platform() -> Iterator[Platform]:
    stand_in = Platform()
    yield stand_in
    stand_in.close()


def entry_study(server, name: str, **fields: str) -> str:
    """A study made through the services on the server's database; returns its entry link."""
    from app.db.engine import make_engine, make_session_factory
    from app.db.models import Study
    from app.services.studies.catalogue import create_study
    from app.services.studies.form import StudyForm, validate_study

    engine = make_engine(server.database_url)
    try:
        factory = make_session_factory(engine)
        design, _ = validate_study(StudyForm(name=name, links="0", **fields))
        study_id, _ = create_study(factory, design, 0, server.base_url)
        with factory() as db:
            key = db.get(Study, study_id).entry_key
    finally:
        engine.dispose()
    return f"{server.base_url}/join/{key}"


# ---- the participant's walk, step by step -----------------------------------------------------


# What the page showed when a wait timed out: its data attributes and every visible message.
PAGE_STATE = """() => ({
  dataset: Object.assign({}, document.body.dataset),
  messages: [...document.querySelectorAll("[role=alert], [role=status], .q-error, #questionnaire-message")]
    .filter((node) => !node.hidden && node.textContent.trim())
    .map((node) => node.id + ": " + node.textContent.trim()),
})"""


def wait_view(page, view: str, server=None) -> None:
    """Wait for the page's view; on a timeout, fail with what the page and the server said."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    try:
        page.wait_for_function("v => document.body.dataset.view === v", arg=view, timeout=60_000)
    except PlaywrightTimeout:
        log = (server.data_dir / "server.log").read_text()[-3000:] if server is not None else ""
        pytest.fail(f"no {view!r} view within 60 s; the page: {page.evaluate(PAGE_STATE)}; server log tail:\n{log}")


def agree_to_consent(page, server) -> None:
    wait_view(page, "consent")
    page.focus("#consent-agree")
    page.keyboard.press("Enter")


def start_instructions(page, server) -> None:
    wait_view(page, "instructions")
    page.keyboard.press("Enter")


def pass_practice(page, server) -> None:
    wait_view(page, "practice")
    token = token_of(urlsplit(page.url).path)
    questions = httpx.get(f"{server.base_url}/api/sessions/{token}/protocol", timeout=60).json()["practice"]
    for number, question in enumerate(questions):
        page.wait_for_function("n => document.body.dataset.practice === n", arg=str(number))
        for key in keys_for(question):
            page.keyboard.press(key)
        page.wait_for_function("() => document.body.dataset.practiceFeedback === 'success'")
        page.keyboard.press("Enter")


def answer(page, server, count: int | None = None) -> dict | None:
    """Answer ``count`` training questions (all if None) as the simulated human; the pending
    one after (None once the training is over)."""
    token = token_of(urlsplit(page.url).path)
    seq, answered = -1, 0
    while count is None or answered < count:
        page.wait_for_function(
            "prev => document.body.dataset.view !== 'training' ||"
            " (document.body.dataset.ready === '1' && document.body.dataset.seq !== String(prev))",
            arg=seq,
            timeout=60_000,
        )
        if page.evaluate("document.body.dataset.view") != "training":
            return None
        query = httpx.get(f"{server.base_url}/api/sessions/{token}", timeout=60).json()["query"]
        shown = (int(page.evaluate("document.body.dataset.seq")), page.evaluate("document.body.dataset.kind"))
        assert (query["seq"], query["kind"]) == shown
        for key in keys_for(query):
            page.keyboard.press(key)
        seq, answered = query["seq"], answered + 1
        assert answered < 400, "the session should have finished long ago"
    return wait_ready(page, seq)


def finish_training(page, server) -> None:
    wait_view(page, "training")
    assert answer(page, server) is None


def fill_questionnaire(page, server) -> None:
    wait_view(page, "questionnaire")
    for item in TLX_IDS:
        page.focus(f"#q-input-{item}")
        page.keyboard.press("ArrowRight")
    for item, value in (("understood", "6"), ("device", "1")):
        page.focus(f'#q-{item} input[value="{value}"]')
        page.keyboard.press("Space")
    page.focus("#questionnaire-submit")
    page.keyboard.press("Enter")


def watch_the_debrief(page, server) -> None:
    wait_view(page, "completion", server)
    page.wait_for_function("() => document.body.dataset.debrief === 'done'", timeout=60_000)


def continue_to_platform(page, server) -> None:
    page.click("#completion-link")
    page.wait_for_selector("#platform")


PROTOCOL: list[Callable] = [
    agree_to_consent,
    start_instructions,
    pass_practice,
    finish_training,
    fill_questionnaire,
    watch_the_debrief,
    continue_to_platform,
]


# ---- the tests ----------------------------------------------------------------------------------


def test_a_prolific_arrival_trains_resumes_and_returns_to_the_platform_with_the_code(server, browser, platform):
    join = entry_study(
        server,
        "prolific e2e",
        algorithms=["jpal-ha"],
        seed_policy="fixed",
        seeds=str(SEED),
        completion_code_mode="fixed",
        fixed_completion_code=FIXED_CODE,
        completion_redirect_url=f"{platform.base_url}/complete?cc={{code}}&pid={{PROLIFIC_PID}}&study={{STUDY_ID}}"
        "&session={SESSION_ID}",
        protocol=json.dumps(EXAMPLE_PROTOCOL),  # every page on
    )
    first_visit = browser.new_context(viewport={"width": 1280, "height": 720})
    page = first_visit.new_page()
    page.goto(join + "?" + "&".join(f"{k}={v}" for k, v in PROLIFIC.items()))
    assert urlsplit(page.url).path.startswith("/s/")
    for step in PROTOCOL[: PROTOCOL.index(finish_training)]:
        step(page, server)
    wait_view(page, "training")
    pending = answer(page, server, count=5)
    assert pending is not None
    first_visit.close()

    # The same PID comes back from the platform in a fresh browser (no cookie): its own session.
    second_visit = browser.new_context(viewport={"width": 1280, "height": 720})
    page = second_visit.new_page()
    page.goto(join + "?" + "&".join(f"{k}={v}" for k, v in PROLIFIC.items()))
    assert wait_ready(page, None) == pending
    assert page.evaluate("document.body.dataset.view") == "training"  # consent and practice are behind
    for step in PROTOCOL[PROTOCOL.index(finish_training) :]:
        step(page, server)
    second_visit.close()

    (path,) = [p for p in platform.received if p != "/favicon.ico"]  # chromium asks for one
    assert urlsplit(path).path == "/complete"
    assert dict(parse_qsl(urlsplit(path).query)) == {
        "cc": FIXED_CODE,
        "pid": PROLIFIC["PROLIFIC_PID"],
        "study": PROLIFIC["STUDY_ID"],
        "session": PROLIFIC["SESSION_ID"],
    }
    again = httpx.get(join, params=PROLIFIC, timeout=60)  # finished: "already completed", with the code
    assert again.status_code == 200 and "already completed" in again.text and FIXED_CODE in again.text


def test_a_decline_lands_on_the_screen_out_url_with_the_screen_out_code(server, page, platform):
    join = entry_study(
        server,
        "decline e2e",
        algorithms=["jpal"],
        protocol=json.dumps(EXAMPLE_PROTOCOL),
        screenout_redirect_url=f"{platform.base_url}/screenout?cc={{code}}&pid={{PROLIFIC_PID}}",
        screenout_code="SCREENED",
    )
    page.goto(join + "?PROLIFIC_PID=declines")
    wait_view(page, "consent")
    page.click("#consent-decline")
    page.wait_for_selector("#platform")
    (path,) = [p for p in platform.received if p != "/favicon.ico"]
    assert urlsplit(path).path == "/screenout"
    assert dict(parse_qsl(urlsplit(path).query)) == {"cc": "SCREENED", "pid": "declines"}


def test_the_third_arrival_at_a_quota_2_study_sees_full(server, page):
    join = entry_study(server, "quota e2e", algorithms=["jpal", "jpal-ha"], max_participants="2")
    for pid in ("first", "second"):
        assert httpx.get(join, params={"PROLIFIC_PID": pid}, timeout=60).status_code == 303
    page.goto(join + "?PROLIFIC_PID=third")
    assert page.evaluate("document.body.dataset.entry") == "full"
    assert page.text_content("#entry-title") == "This study is full"


@pytest.mark.parametrize("server", [2], indirect=True)
def test_a_join_flood_on_two_workers_makes_one_balanced_session_per_id(server):
    # every arrival from this one machine: no per-client rate here (the next test floods with one)
    study_url = entry_study(server, "flood e2e", algorithms=["parenting", "jpal", "jpal-ha"], entry_rate_limit="none")
    key = study_url.rsplit("/", 1)[1]
    pids = [f"flood-{i}" for i in range(300)]  # the 300 arrivals, 30 at a time
    first = flood(server.base_url, key, pids, concurrency=30)
    study_id = _study_id(server, key)
    counts = algorithm_counts(server.database_url, study_id)
    again = flood(server.base_url, key, pids, concurrency=30)
    assert Counter(first.statuses) == Counter(again.statuses) == {303: 300}  # no 5xx
    assert sum(counts.values()) == 300 and max(counts.values()) - min(counts.values()) <= 1 and len(counts) == 3
    assert algorithm_counts(server.database_url, study_id) == counts  # the same ids again: nothing new


# ---- issue 26: a stranger, a flood, a timeout, a stale tab -------------------------------------


def test_a_stranger_with_the_pid_gets_no_session_and_the_session_id_resumes_in_a_new_browser(server, browser):
    join = entry_study(server, "stranger e2e", algorithms=["jpal-ha"], seed_policy="fixed", seeds=str(SEED))
    owner = browser.new_context(viewport={"width": 1280, "height": 720})
    page = owner.new_page()
    page.goto(join + "?" + "&".join(f"{k}={v}" for k, v in PROLIFIC.items()))
    start_instructions(page, server)
    pending = answer(page, server, count=2)
    assert pending is not None
    stranger = httpx.get(
        join, params={"PROLIFIC_PID": PROLIFIC["PROLIFIC_PID"]}, timeout=60
    )  # another address, no cookie
    assert stranger.status_code == 403 and "/s/" not in stranger.text and "set-cookie" not in stranger.headers
    page.goto(join + "?" + "&".join(f"{k}={v}" for k, v in PROLIFIC.items()))  # its own browser: its cookie
    assert wait_ready(page, None) == pending
    owner.close()
    again = browser.new_context(viewport={"width": 1280, "height": 720})
    other = again.new_page()
    other.goto(join + "?" + "&".join(f"{k}={v}" for k, v in PROLIFIC.items()))  # new browser, matching SESSION_ID
    assert wait_ready(other, None) == pending
    again.close()


def test_a_flood_of_200_ids_from_one_client_makes_at_most_the_limit_and_another_client_gets_in(
    tmp_path, data_dir_database
):
    """Behind a trusted proxy (`--forwarded-allow-ips`): the client is the forwarded address."""
    server = start_server(tmp_path, data_dir_database, extra_args=("--forwarded-allow-ips", "127.0.0.1"))
    try:
        study_url = entry_study(server, "rate e2e", algorithms=["jpal", "jpal-ha"])
        key = study_url.rsplit("/", 1)[1]
        statuses = Counter()
        with httpx.Client(base_url=server.base_url, timeout=60, headers={"X-Forwarded-For": "198.51.100.7"}) as one:
            for number in range(200):
                one.cookies.clear()
                statuses[one.get(f"/join/{key}", params={"PROLIFIC_PID": f"fake-{number}"}).status_code] += 1
        other = httpx.get(
            study_url, params={"PROLIFIC_PID": "real"}, headers={"X-Forwarded-For": "203.0.113.9"}, timeout=60
        )
        print(f"flood: {dict(statuses)} of 200; the other client's arrival: {other.status_code}")
        assert statuses == {303: 10, 429: 190}
        assert other.status_code == 303 and other.headers["location"].startswith("/s/")
        assert sum(algorithm_counts(server.database_url, _study_id(server, key)).values()) == 11
    finally:
        server.process.terminate()
        server.process.wait(timeout=10)


def test_an_open_page_learns_of_its_timeout_and_its_return_link_reaches_the_platform(server, page, platform):
    join = entry_study(
        server,
        "timeout e2e",
        algorithms=["jpal"],
        idle_limit_min="1",
        screenout_redirect_url=f"{platform.base_url}/screenout?cc={{code}}&pid={{PROLIFIC_PID}}",
        screenout_code="TIMEDOUT",
    )
    arrival = httpx.get(join, params={"PROLIFIC_PID": "slow"}, timeout=60)
    token = token_of(arrival.headers["location"])
    _set_last_activity(server, token, seconds_ago=56)  # 4 s left of the minute
    page.goto(f"{server.base_url}/s/{token}")
    wait_view(page, "instructions")
    wait_view(page, "error")  # no key pressed: the page looked again when the limit ran out
    link = page.wait_for_selector("#error-screenout-link")
    assert link.is_visible() and page.text_content("#error-title") == "This session has timed out"
    page.reload()
    page.click("#error-screenout-link")
    page.wait_for_selector("#platform")
    (path,) = [p for p in platform.received if p != "/favicon.ico"]
    assert dict(parse_qsl(urlsplit(path).query)) == {"cc": "TIMEDOUT", "pid": "slow"}


def test_a_stale_tab_says_the_question_was_answered_elsewhere_and_moves_to_the_current_one(server, browser):
    join = entry_study(server, "stale e2e", algorithms=["jpal-ha"], seed_policy="fixed", seeds=str(SEED))
    url = join + "?" + "&".join(f"{k}={v}" for k, v in PROLIFIC.items())
    contexts = [browser.new_context(viewport={"width": 1280, "height": 720}) for _ in range(2)]
    try:
        fresh, stale = (context.new_page() for context in contexts)
        fresh.goto(url)
        start_instructions(fresh, server)
        first = answer(fresh, server, count=1)
        stale.goto(url)  # another browser on the same session (its SESSION_ID matches)
        assert wait_ready(stale, None) == first
        token = token_of(urlsplit(stale.url).path)
        stale_query = httpx.get(f"{server.base_url}/api/sessions/{token}", timeout=60).json()["query"]
        current = answer(fresh, server, count=3)
        assert current is not None and current["seq"] > first["seq"] + 1
        assert int(stale.evaluate("document.body.dataset.seq")) == first["seq"]  # still the old question
        for key in keys_for(stale_query):
            stale.keyboard.press(key)
        stale.wait_for_function("() => document.body.dataset.stale === '1'")
        assert "answered in another window" in stale.text_content("#message")
        assert wait_ready(stale, first["seq"]) == current
        assert httpx.get(f"{server.base_url}/api/sessions/{token}", timeout=60).json()["query"]["seq"] == current["seq"]
    finally:
        for context in contexts:
            context.close()


def _set_last_activity(server, token: str, seconds_ago: int) -> None:
    from datetime import timedelta

    from sqlalchemy import update

    from app.db.engine import make_engine
    from app.db.models import ParticipantSession, utc_now
    from app.services.participant import hash_token

    engine = make_engine(server.database_url)
    try:
        with engine.begin() as db:
            db.execute(
                update(ParticipantSession)
                .where(ParticipantSession.token_hash == hash_token(token))
                .values(last_activity_at=utc_now() - timedelta(seconds=seconds_ago))
            )
    finally:
        engine.dispose()


def _study_id(server, key: str) -> int:
    from sqlalchemy import select

    from app.db.engine import make_engine
    from app.db.models import Study

    engine = make_engine(server.database_url)
    try:
        with engine.connect() as db:
            return int(db.scalar(select(Study.id).where(Study.entry_key == key)))
    finally:
        engine.dispose()
