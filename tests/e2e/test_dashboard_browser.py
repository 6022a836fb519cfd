"""An experimenter runs a two-algorithm study from the dashboard in chromium, against `jpal serve`:
login, study form, links, live monitor, replay, CSV exports and the study's analysis page."""

from __future__ import annotations

import csv
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import httpx
from sqlalchemy import create_engine, func, select

from app.db.models import ParticipantSession, SessionAnswer, SessionEvent
from app.services.simulation.bot import play
from tests.e2e.test_participant_browser import keys_for, token_of, wait_ready

USERNAME = "experimenter"
PASSWORD = "correct horse battery"
KEYBOARD_ANSWERS = 6
VIEWPORT = {"width": 1280, "height": 800}

MONITOR_ROW = """([id, column, text]) => {
  const row = document.querySelector(`#monitor-rows tr[data-session="${id}"]`);
  return row !== null && row.cells[column].textContent.trim() === text;
}"""
STATUS, QUESTIONS = 2, 5  # columns of the monitor table


def create_user(server) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "app.cli", "admin", "create-user", USERNAME, "--password-stdin"],
        input=PASSWORD + "\n",
        env=server.env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr


def wait_row(page, session_id: int, column: int, text: str, timeout: int = 60_000) -> None:
    page.wait_for_function(MONITOR_ROW, arg=[session_id, column, text], timeout=timeout)


def play_with_keyboard(page, url: str, base_url: str, answers: int) -> int:
    """Start the session at ``url`` and give ``answers`` answers with the keyboard; the number of
    them that were questions (not episode gates), which is what the monitor counts."""
    page.goto(url)
    page.wait_for_function("() => document.body.dataset.view === 'instructions'")
    page.keyboard.press("Enter")
    seq = None
    questions = 0
    for _ in range(answers):
        shown = wait_ready(page, seq)
        assert shown is not None, "the session ended too early"
        query = httpx.get(f"{base_url}/api/sessions/{token_of(url)}", timeout=60).json()["query"]
        assert (query["seq"], query["kind"]) == (shown["seq"], shown["kind"])
        for key in keys_for(query):
            page.keyboard.press(key)
        questions += query["kind"] != "episode_gate"
        seq = query["seq"]
    assert wait_ready(page, seq) is not None  # the last answer is stored: the next question is shown
    return questions


def download(page, link_text: str) -> list[dict[str, str]]:
    with page.expect_download() as info:
        page.get_by_role("link", name=link_text, exact=True).click()
    path = info.value.path()
    with Path(path).open(encoding="utf-8-sig", newline="") as handle:
        return list(csv.DictReader(handle))


def test_an_experimenter_runs_a_study_from_the_dashboard(server, browser, screenshot_dir):
    create_user(server)
    experimenter = browser.new_context(viewport=VIEWPORT)
    participants = [browser.new_context(viewport=VIEWPORT) for _ in range(2)]
    page = experimenter.new_page()
    try:
        # 1. the dashboard asks for a login; log in through the form
        page.goto(f"{server.base_url}/dashboard")
        address = urlsplit(page.url)
        assert address.path == "/login" and parse_qs(address.query) == {"next": ["/dashboard"]}
        page.screenshot(path=str(screenshot_dir / "dashboard-login.png"))
        page.fill("#username", USERNAME)
        page.fill("#password", PASSWORD)
        page.get_by_role("button", name="Log in").click()
        page.wait_for_url(f"{server.base_url}/dashboard")
        assert page.locator(".logout span").text_content() == USERNAME

        # 2. a study with two algorithms and two links
        page.click("#new-study")
        page.wait_for_url("**/dashboard/studies/new")
        page.fill("#name", "Browser study")
        page.fill("#description", "Teach the robot to reach the goal without drowning.")
        for algorithm in ("jpal", "jpal-ha"):
            page.check(f"input[name=algorithms][value={algorithm}]")
        page.fill("#links", "2")
        page.screenshot(path=str(screenshot_dir / "dashboard-study-new.png"), full_page=True)
        page.get_by_role("button", name="Create study").click()
        page.wait_for_selector("#new-links")
        links = page.input_value("#new-links").split()
        assert len(links) == 2 and all(link.startswith(f"{server.base_url}/s/") for link in links)
        cells = page.locator("#new-links-table tbody tr").evaluate_all(
            "rows => rows.map(row => [Number(row.cells[0].textContent), row.cells[1].textContent.trim()])"
        )
        assert [algorithm for _id, algorithm in cells] == ["jpal", "jpal-ha"]
        session_ids = [session_id for session_id, _algorithm in cells]
        page.screenshot(path=str(screenshot_dir / "dashboard-links.png"), full_page=True)

        # 3. the live monitor follows both participants without a reload
        page.get_by_role("link", name="Back to the study").click()
        page.wait_for_url("**/dashboard/studies/*")
        study_id = int(urlsplit(page.url).path.rstrip("/").rsplit("/", 1)[-1])
        page.wait_for_function("() => Number(document.getElementById('monitor').dataset.updates || 0) >= 1")
        for session_id in session_ids:
            wait_row(page, session_id, STATUS, "created")
        page.evaluate("() => { window.jpalSamePage = true; }")  # survives only if the page is never reloaded

        browser_pages = [context.new_page() for context in participants]
        questions = play_with_keyboard(browser_pages[0], links[0], server.base_url, KEYBOARD_ANSWERS)
        wait_row(page, session_ids[0], STATUS, "running")
        wait_row(page, session_ids[0], QUESTIONS, str(questions))
        browser_pages[1].goto(links[1])
        browser_pages[1].wait_for_function("() => document.body.dataset.view === 'instructions'")

        with ThreadPoolExecutor(max_workers=2) as pool:
            results = list(pool.map(play, links))
        assert all(result.state["status"] == "finished" for result in results)
        for session_id in session_ids:
            wait_row(page, session_id, STATUS, "finished")
        assert page.evaluate("() => window.jpalSamePage === true"), "the study page was reloaded"
        page.wait_for_function("() => document.getElementById('monitor').dataset.mode === 'stream'")  # SSE, not polling
        page.screenshot(path=str(screenshot_dir / "dashboard-monitor.png"), full_page=True)

        # 4. the replay of the keyboard session, stepped with the arrow keys
        page.locator(f'#monitor-rows tr[data-session="{session_ids[0]}"]').get_by_role("link", name="Replay").click()
        page.wait_for_url(f"**/dashboard/sessions/{session_ids[0]}/replay")
        page.wait_for_function("() => document.getElementById('replay').dataset.ready === '1'")
        frames = int(page.text_content("#replay-position").split("/")[1])
        assert frames > 6 and page.get_attribute("#replay", "data-frame") == "0"
        texts = [page.text_content("#frame-text")]
        for index in range(1, 6):
            page.keyboard.press("ArrowRight")
            page.wait_for_function("i => document.getElementById('replay').dataset.frame === String(i)", arg=index)
            texts.append(page.text_content("#frame-text"))
        page.keyboard.press("ArrowLeft")
        page.wait_for_function("() => document.getElementById('replay').dataset.frame === '4'")
        assert page.text_content("#replay-position") == f"5 / {frames}"
        assert page.text_content("#frame-text") == texts[4] and len(set(texts)) > 1
        assert page.input_value("#replay-range") == "4"
        page.wait_for_function(
            """() => {
              const policy = document.querySelectorAll('#replay-grid .layer-policy .policy');
              return policy.length > 0 && !document.getElementById('frame-policy').textContent.includes('loading');
            }""",
            timeout=60_000,
        )
        assert page.locator("#replay-grid .layer-policy .policy-best").count() > 0
        assert page.locator("#replay-grid .layer-agent .agent").count() == 1
        assert page.is_hidden("#replay-error")
        page.screenshot(path=str(screenshot_dir / "dashboard-replay.png"), full_page=True)

        # 5. sessions.csv and events.csv agree with the database
        page.goto(f"{server.base_url}/dashboard/studies/{study_id}")
        sessions_csv = download(page, "sessions.csv")
        events_csv = download(page, "events.csv")
        engine = create_engine(server.database_url)
        with engine.connect() as db:
            stored = db.execute(
                select(ParticipantSession.id, ParticipantSession.answers_count, ParticipantSession.events_count).where(
                    ParticipantSession.study_id == study_id
                )
            ).all()
            answers = dict(
                db.execute(
                    select(SessionAnswer.session_id, func.count())
                    .where(SessionAnswer.session_id.in_(session_ids))
                    .group_by(SessionAnswer.session_id)
                ).all()
            )
            events = db.scalar(
                select(func.count()).select_from(SessionEvent).where(SessionEvent.session_id.in_(session_ids))
            )
        engine.dispose()
        assert sorted(row.id for row in stored) == session_ids
        assert len(sessions_csv) == 2
        by_id = {int(row["session_id"]): row for row in sessions_csv}
        for row in stored:
            exported = by_id[row.id]
            assert int(exported["answers_count"]) == row.answers_count == answers[row.id]
            assert int(exported["events_count"]) == row.events_count
            assert exported["status"] == "finished" and int(exported["study_id"]) == study_id
            assert int(exported["answers_count"]) == sum(
                1 for event in events_csv if int(event["session_id"]) == row.id and event["event_type"] == "answer"
            )
        assert len(events_csv) == events == sum(row.events_count for row in stored)

        # 6. the study's analysis page: every plot loads
        page.get_by_role("link", name="Analysis", exact=True).click()
        page.wait_for_url(f"**/dashboard/studies/{study_id}/analysis")
        plots = page.locator(".plots img")
        assert plots.count() == 8
        for index in range(plots.count()):
            plots.nth(index).scroll_into_view_if_needed()  # they are loading="lazy"
        page.wait_for_function(
            "() => [...document.querySelectorAll('.plots img')].every(img => img.complete && img.naturalWidth > 0)",
            timeout=60_000,
        )
        page.evaluate("() => window.scrollTo(0, 0)")
        page.screenshot(path=str(screenshot_dir / "dashboard-analysis.png"), full_page=True)
    finally:
        for context in (*participants, experimenter):
            context.close()
