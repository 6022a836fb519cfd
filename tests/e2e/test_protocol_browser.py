"""The whole protocol in chromium against `jpal serve`: consent, instructions, practice (a wrong
answer explained and retried), a short training, the questionnaire (its missing answers named),
the debrief's greedy walk; on a laptop with the keyboard and on a 390-px phone by touch, with no
page wider than the screen. And a decline, which ends at the closing message."""

from __future__ import annotations

import httpx
from sqlalchemy import select

from app.core.gridworld import GridMap
from app.core.oracle import SimulatedHuman
from app.db.engine import make_engine, make_session_factory
from app.db.models import PageVisit, ParticipantSession, PracticeAnswer, QuestionnaireAnswer
from app.services.participant import SessionManager, hash_token
from app.services.participant.protocol.assign import give_protocol
from app.services.participant.protocol.spec import EXAMPLE_PROTOCOL, TLX_IDS
from app.services.participant.wire import answer_to_wire, query_from_json

# A small island: a session on it ends after a handful of answers (seed 2: five).
SMALL_MAP = GridMap.from_ascii(["#####", "#A.G#", "#.W.#", "#####"])
HUMAN = SimulatedHuman(SMALL_MAP)
PREFERENCE_KEYS = {"first": "1", "second": "2", "either": "e", "neither": "n", "none": "0"}
LAPTOP = {"viewport": {"width": 1280, "height": 720}}
PHONE = {"viewport": {"width": 390, "height": 844}, "has_touch": True, "is_mobile": True, "device_scale_factor": 2}


def answer_keys(query: dict) -> list[str]:
    """The keys of the simulated human's answer (those of the training page and the practice)."""
    if query["kind"] == "episode_gate":
        return ["Enter"]
    preference, warning = answer_to_wire(HUMAN.answer(query_from_json(query)))
    keys = [] if preference is None else [PREFERENCE_KEYS[preference]]
    return keys + ([] if warning is None else ["w" if warning else "n"])


def wrong_keys(query: dict) -> list[str]:
    right = answer_keys(query)
    flipped = {"1": "2", "2": "1", "0": "1", "e": "1", "n": "w", "w": "n"}
    return [flipped[right[0]], *right[1:]]


def fits_the_screen(page) -> bool:
    return page.evaluate("document.documentElement.scrollWidth <= document.documentElement.clientWidth")


def wait_view(page, view: str) -> None:
    page.wait_for_function("v => document.body.dataset.view === v", arg=view, timeout=60_000)


def press_or_tap(page, touch: bool, keys: list[str], scope: str) -> None:
    for key in keys:
        if touch:
            page.tap(f'{scope} button[data-key="{key}"]')
        else:
            page.keyboard.press(key)


def new_session(server, seed: int = 2) -> tuple[str, SessionManager]:
    manager = SessionManager(make_session_factory(make_engine(server.database_url)))
    give_protocol(manager.session_factory, "e2e protocol", EXAMPLE_PROTOCOL)
    token, _ = manager.create_session(study_name="e2e protocol", algorithm="jpal-ha", grid=SMALL_MAP, seed=seed)
    return token, manager


def walk_the_protocol(server, page, touch: bool, shots, name: str) -> None:
    token, manager = new_session(server)
    errors: list[str] = []
    page.on("pageerror", lambda error: errors.append(str(error)))
    page.goto(f"{server.base_url}/s/{token}")
    wait_view(page, "consent")
    assert fits_the_screen(page)
    page.screenshot(path=str(shots / f"protocol-consent-{name}.png"))
    if touch:
        page.tap("#consent-agree")
    else:
        page.focus("#consent-agree")
        page.keyboard.press("Enter")
    wait_view(page, "instructions")
    page.tap("#start-button") if touch else page.keyboard.press("Enter")

    wait_view(page, "practice")
    questions = httpx.get(f"{server.base_url}/api/sessions/{token}/protocol", timeout=30).json()["practice"]
    for number, question in enumerate(questions):
        page.wait_for_function("n => document.body.dataset.practice === n", arg=str(number))
        assert fits_the_screen(page)
        if number == 0:  # a wrong answer: explained, asked again
            press_or_tap(page, touch, wrong_keys(question), "#practice-answers")
            page.wait_for_function("() => document.body.dataset.practiceFeedback === 'warning'")
            assert "water" in page.text_content("#practice-feedback")
            page.screenshot(path=str(shots / f"protocol-practice-{name}.png"))
        press_or_tap(page, touch, answer_keys(question), "#practice-answers")
        page.wait_for_function("() => document.body.dataset.practiceFeedback === 'success'")
        page.tap("#practice-next") if touch else page.keyboard.press("Enter")

    wait_view(page, "training")
    seq = -1
    for _ in range(200):  # the training: the training page's keys
        page.wait_for_function(
            "prev => document.body.dataset.view !== 'training' ||"
            " (document.body.dataset.ready === '1' && document.body.dataset.seq !== String(prev))",
            arg=seq,
            timeout=60_000,
        )
        if page.evaluate("document.body.dataset.view") != "training":
            break
        query = httpx.get(f"{server.base_url}/api/sessions/{token}", timeout=60).json()["query"]
        for key in answer_keys(query):
            page.keyboard.press(key)
        seq = query["seq"]

    wait_view(page, "questionnaire")
    assert fits_the_screen(page)
    page.tap("#questionnaire-submit") if touch else page.click("#questionnaire-submit")
    page.wait_for_selector("#q-error-tlx_mental:not([hidden])")  # the page says which item needs an answer
    for item in TLX_IDS:
        slider = f"#q-input-{item}"
        if touch:
            page.tap(slider)
        else:
            page.focus(slider)
            page.keyboard.press("ArrowRight")
        page.wait_for_selector(f'{slider}[data-untouched="0"]')
    for item, value in (("understood", "6"), ("device", "1")):
        label = f'#q-{item} label:has(input[value="{value}"])'
        if touch:
            page.tap(label)
        else:
            page.focus(f'#q-{item} input[value="{value}"]')
            page.keyboard.press("Space")
    page.fill("#q-comments textarea", "<b>fine</b>")
    page.screenshot(path=str(shots / f"protocol-questionnaire-{name}.png"), full_page=True)
    if touch:
        page.tap("#questionnaire-submit")
    else:
        page.focus("#questionnaire-submit")
        page.keyboard.press("Enter")

    wait_view(page, "completion")
    page.wait_for_function("() => document.body.dataset.debrief === 'done'", timeout=60_000)
    assert fits_the_screen(page)
    assert page.evaluate("document.body.dataset.debriefEnd") == "goal"  # seed 2 learns the way
    assert "reached the goal" in page.text_content("#debrief-status") and page.text_content("#completion-code").strip()
    page.screenshot(path=str(shots / f"protocol-debrief-{name}.png"), full_page=True)

    assert not errors
    with manager.session_factory() as db:
        session = db.scalar(select(ParticipantSession).where(ParticipantSession.token_hash == hash_token(token)))
        assert (session.status, session.consent_choice) == ("finished", "agreed") and session.questionnaire_at
        practice = db.scalars(select(PracticeAnswer).where(PracticeAnswer.session_id == session.id)).all()
        assert [a.correct for a in practice] == [False, True, True, True]
        answers = db.scalars(select(QuestionnaireAnswer).where(QuestionnaireAnswer.session_id == session.id)).all()
        by_item = {a.item_id: a for a in answers}
        # a tap on the middle, or the first arrow key (it sets the slider where it stands): the midpoint
        assert by_item["tlx_mental"].value_number == 50 and by_item["understood"].value_number == 6
        assert by_item["comments"].value_text == "<b>fine</b>"
        visits = db.scalars(select(PageVisit).where(PageVisit.session_id == session.id)).all()
        pages = {v.page: v for v in visits}
        assert set(pages) == {"consent", "instructions", "practice", "training", "questionnaire", "debrief"}
        assert all(pages[p].left_at for p in ("consent", "instructions", "practice", "training", "questionnaire"))


def test_a_participant_walks_the_whole_protocol_on_a_laptop_and_a_phone_and_another_declines(
    server, browser, screenshot_dir
):
    for touch, options, name in ((False, LAPTOP, "laptop"), (True, PHONE, "phone")):
        context = browser.new_context(**options)
        walk_the_protocol(server, context.new_page(), touch, screenshot_dir, name)
        context.close()

    token, manager = new_session(server, seed=3)
    context = browser.new_context(**PHONE)
    page = context.new_page()
    page.goto(f"{server.base_url}/s/{token}")
    wait_view(page, "consent")
    page.tap("#consent-decline")
    wait_view(page, "declined")  # no screen-out redirect in this study: the closing message
    assert fits_the_screen(page)
    context.close()
    with manager.session_factory() as db:
        session = db.scalar(select(ParticipantSession).where(ParticipantSession.token_hash == hash_token(token)))
        assert (session.status, session.consent_choice) == ("declined", "declined") and session.answers_count == 0
