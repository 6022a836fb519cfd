"""Long texts at 1280 px: the monitor with a 200-character participant id fits the window (the id
shortened, the whole of it on hover and focus), and the German training page's status labels
("DURCHGANG") stay whole words."""

from __future__ import annotations

import re

import httpx

from tests.e2e.test_dashboard_browser import PASSWORD, USERNAME, create_user
from tests.e2e.test_language_and_layout_browser import short_session_url
from tests.e2e.test_protocol_browser import LAPTOP, wait_view
from tests.e2e.test_study_entry import entry_study

LONG_ID = "p" * 150 + "0123456789" * 5  # 200 characters, as a platform may send


def test_the_monitor_fits_1280_px_with_a_200_character_id(server, browser):
    create_user(server)
    join = entry_study(server, "long ids")
    arrived = httpx.get(join, params={"PROLIFIC_PID": LONG_ID}, timeout=60, follow_redirects=True)
    assert arrived.status_code == 200
    context = browser.new_context(**LAPTOP)
    page = context.new_page()
    try:
        page.goto(f"{server.base_url}/login")
        page.fill("#username", USERNAME)
        page.fill("#password", PASSWORD)
        page.get_by_role("button", name="Log in").click()
        page.wait_for_url(f"{server.base_url}/dashboard")
        page.get_by_role("link", name="long ids").click()
        page.wait_for_selector("#monitor-rows .participant-id")
        page.wait_for_function("() => Number(document.getElementById('monitor').dataset.updates || 0) >= 1")
        widths = page.evaluate(
            """() => ({page: document.documentElement.scrollWidth, window: window.innerWidth,
                      table: document.querySelector('table.monitor').scrollWidth,
                      wrap: document.querySelector('#monitor .table-wrap').clientWidth})"""
        )
        assert widths["page"] <= widths["window"] and widths["table"] <= widths["wrap"], widths
        shown = page.locator("#monitor-rows .participant-id").first
        assert LONG_ID in shown.get_attribute("title")  # the whole id on hover
        cut = "el => el.scrollWidth > el.clientWidth"
        assert shown.evaluate(cut)  # shortened (an ellipsis) while not in focus
        shown.focus()
        assert not shown.evaluate(cut)  # the whole id, wrapped, on focus (the keyboard's hover)
        assert LONG_ID in shown.inner_text().replace("\n", "")
    finally:
        context.close()


def test_the_german_status_labels_stay_whole_words_at_1280_px(server, browser):
    context = browser.new_context(locale="de-DE", **LAPTOP)
    page = context.new_page()
    try:
        page.goto(short_session_url(server, "de"))
        wait_view(page, "instructions")
        page.click("#start-button")
        wait_view(page, "training")
        labels = page.eval_on_selector_all(
            ".status-item dt",
            """nodes => nodes.map(node => {
                 const range = document.createRange();
                 range.selectNodeContents(node);
                 const lines = new Set([...range.getClientRects()].map(r => Math.round(r.top)));
                 return [node.innerText, lines.size];
               })""",
        )
        assert any(re.fullmatch("DURCHGANG", text) for text, _ in labels), labels
        assert all(lines == 1 for _, lines in labels), labels
    finally:
        context.close()
