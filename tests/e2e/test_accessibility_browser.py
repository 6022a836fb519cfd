"""axe-core (the copy axe-playwright-python ships) on every page of the protocol, in English and
in German, with and without the questionnaire's error messages: no violation of any rule. And a
NASA-TLX slider shows no value until it is set, then any value counts, the midpoint included (set
by keyboard here; by touch in test_german_protocol_browser, by mouse below)."""

from __future__ import annotations

import json
from importlib import resources
from urllib.parse import urlsplit

import httpx
import pytest
from sqlalchemy import select

from app.core.oracle import SimulatedHuman
from app.db.engine import make_engine
from app.db.models import ParticipantSession, QuestionnaireAnswer
from app.services.participant import hash_token
from app.services.participant.protocol.spec import EXAMPLE_PROTOCOL, TLX_IDS
from tests.e2e.test_language_and_layout_browser import train
from tests.e2e.test_participant_browser import token_of
from tests.e2e.test_protocol_browser import LAPTOP, SMALL_MAP, answer_keys, press_or_tap, wait_view, wrong_keys
from tests.e2e.test_study_entry import entry_study

AXE_JS = resources.files("axe_playwright_python").joinpath("axe.min.js").read_text(encoding="utf-8")
COUNTS: dict[str, int] = {}
SLIDER_PAGES = {"consent": False, "instructions": True, "practice": False, "questionnaire": True, "debrief": False}


def axe_violations(page, where: str) -> list[str]:
    """Every axe-core violation on the page as "rule (impact): nodes"; counted in COUNTS."""
    if not page.evaluate("typeof window.axe !== 'undefined'"):
        page.add_script_tag(content=AXE_JS)
    result = page.evaluate("() => axe.run(document, { resultTypes: ['violations'] })")
    found = [
        f"{v['id']} ({v['impact']}): {', '.join(n['target'][0] for n in v['nodes'][:6])}" for v in result["violations"]
    ]
    COUNTS[where] = len(found)
    return found


@pytest.mark.parametrize("language", ["en", "de"])
def test_axe_finds_no_violation_on_any_protocol_page(server, browser, language):
    join = entry_study(
        server,
        f"axe {language}",
        language=language,
        map_art="\n".join(SMALL_MAP.art),
        seed_policy="fixed",
        seeds="2",
        protocol=json.dumps(EXAMPLE_PROTOCOL),
        completion_redirect_url="https://platform.example/done?cc={code}",
    )
    # bypass_csp: the pages allow only their own scripts; axe-core is added by the test
    context = browser.new_context(reduced_motion="reduce", locale=language, bypass_csp=True, **LAPTOP)
    page = context.new_page()
    problems: dict[str, list[str]] = {}

    def check(where: str) -> None:
        found = axe_violations(page, f"{language} {where}")
        if found:
            problems[where] = found

    try:
        page.goto(f"{join}?PROLIFIC_PID=axe{language}")
        wait_view(page, "consent")
        token = token_of(urlsplit(page.url).path)
        check("consent")
        page.click("#consent-agree")
        wait_view(page, "instructions")
        check("instructions")
        page.click("#start-button")
        wait_view(page, "practice")
        questions = httpx.get(f"{server.base_url}/api/sessions/{token}/protocol", timeout=30).json()["practice"]
        for number, question in enumerate(questions):
            page.wait_for_function("n => document.body.dataset.practice === n", arg=str(number))
            if number == 0:
                check("practice")
                press_or_tap(page, False, wrong_keys(question), "#practice-answers")
                page.wait_for_function("() => document.body.dataset.practiceFeedback === 'warning'")
                check("practice, a wrong answer explained")
            press_or_tap(page, False, answer_keys(question), "#practice-answers")
            page.wait_for_function("() => document.body.dataset.practiceFeedback === 'success'")
            page.keyboard.press("Enter")
        wait_view(page, "training")
        check("training")
        train(page, server, token, touch=False, human=SimulatedHuman(SMALL_MAP))
        wait_view(page, "questionnaire")
        check("questionnaire")
        page.click("#questionnaire-submit")
        page.wait_for_selector("#q-error-tlx_mental:not([hidden])")
        check("questionnaire with its missing answers")
        for item in TLX_IDS:
            page.click(f"#q-input-{item}")  # the middle of the track, by mouse: 50
            page.wait_for_selector(f'#q-input-{item}[data-untouched="0"]')
        page.click('#q-understood label:has(input[value="4"])')
        page.click('#q-device label:has(input[value="0"])')
        page.click("#questionnaire-submit")
        wait_view(page, "completion")
        page.wait_for_function("() => document.body.dataset.debrief === 'done'", timeout=60_000)
        check("debrief")
    finally:
        context.close()
    counted = {where: count for where, count in COUNTS.items() if where.startswith(language)}
    print(f"axe violations per page ({language}): {json.dumps(counted)}")
    assert problems == {}, problems


def test_a_slider_shows_no_value_until_set_and_its_midpoint_by_keyboard_counts(server, browser):
    join = entry_study(
        server,
        "slider midpoint",
        map_art="\n".join(SMALL_MAP.art),
        seed_policy="fixed",
        seeds="2",
        protocol=json.dumps({"pages": SLIDER_PAGES, "questionnaire": [{"type": "nasa_tlx"}]}),
    )
    context = browser.new_context(reduced_motion="reduce", **LAPTOP)
    page = context.new_page()
    try:
        page.goto(f"{join}?PROLIFIC_PID=slider1")
        wait_view(page, "instructions")
        token = token_of(urlsplit(page.url).path)
        page.click("#start-button")
        wait_view(page, "training")
        train(page, server, token, touch=False, human=SimulatedHuman(SMALL_MAP))
        page.wait_for_function("() => document.body.dataset.view !== 'training'", timeout=60_000)
        assert page.evaluate("document.body.dataset.view") == "questionnaire", page.evaluate("document.body.dataset")
        for item in TLX_IDS:  # nothing shown as set: no value, "not answered yet" to a screen reader
            slider = page.locator(f"#q-input-{item}")
            assert page.text_content(f"#q-{item} output").strip() == "–"
            assert slider.get_attribute("aria-valuetext") != "50"
            assert slider.get_attribute("data-untouched") == "1"  # protocol.css hides the thumb then
        name = page.get_by_role("slider", name="Mental demand")
        assert name.count() == 1  # the legend names the slider
        for item in TLX_IDS:
            page.focus(f"#q-input-{item}")
            page.keyboard.press("ArrowRight")  # the first key sets the slider where it stands: the midpoint
        page.wait_for_function(
            "() => document.querySelectorAll('input[type=range][data-untouched=\"1\"]').length === 0"
        )
        page.focus("#q-input-tlx_effort")
        page.keyboard.press("ArrowLeft")  # then the keys move it
        assert page.text_content("#q-tlx_mental output").strip() == "50"
        assert page.text_content("#q-tlx_effort output").strip() == "45"
        page.click("#questionnaire-submit")
        wait_view(page, "completion")
    finally:
        context.close()
    engine = make_engine(server.database_url)
    with engine.connect() as db:
        session_id = db.scalar(select(ParticipantSession.id).where(ParticipantSession.token_hash == hash_token(token)))
        values = dict(
            db.execute(
                select(QuestionnaireAnswer.item_id, QuestionnaireAnswer.value_number).where(
                    QuestionnaireAnswer.session_id == session_id
                )
            ).all()
        )
    engine.dispose()
    assert values == {item: (45 if item == "tlx_effort" else 50) for item in TLX_IDS}
