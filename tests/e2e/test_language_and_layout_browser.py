"""The participant page in chromium: in German with no English left, and laid out for a 390-px
phone (by touch) and a laptop (by keyboard), against `jpal serve`."""

from __future__ import annotations

import re

import httpx
import pytest
from sqlalchemy import select

from app.core.gridworld import GridMap
from app.core.oracle import SimulatedHuman
from app.core.queries import Preference
from app.db.engine import make_engine, make_session_factory
from app.db.models import ParticipantSession
from app.languages import catalogue
from app.services.participant import SessionManager, hash_token
from app.services.participant.wire import query_from_json
from tests.e2e.layout import assert_fits_width, assert_tappable
from tests.e2e.test_participant_browser import token_of

HUMAN = SimulatedHuman()
PHONE = {"viewport": {"width": 390, "height": 844}, "is_mobile": True, "has_touch": True, "device_scale_factor": 3}
LAPTOP = {"viewport": {"width": 1280, "height": 720}}
# What the keyboard can answer to each kind of question (the keys legend): each needs a button too.
KEYBOARD_ANSWERS = {
    "episode_gate": {"start-episode"},
    "pair": {"first", "second", "either", "neither"},
    "justified_pair": {"first", "second", "none", "warning", "no-warning"},
    "hypothetical": {"warning", "no-warning"},
    "extra_preference": {"first", "second", "none"},
}
KEYS = {"start-episode": "Enter", "first": "1", "second": "2", "none": "0", "either": "e", "neither": "n"}
KEYS |= {"warning": "w", "no-warning": "n"}
# A short session: seed 3 on this map finishes after a few questions.
SHORT_MAP = ("#####", "#A.G#", "#WWW#", "#####")
SHORT_SEED = 3

_PAGE_TEXTS = """() => {
  const texts = [document.title];
  for (const node of document.querySelectorAll("body *")) {
    if (node instanceof SVGElement) {
      if (node.tagName === "text" && node.textContent.trim()) texts.push(node.textContent);
    } else if (node.checkVisibility() && node.innerText) {
      texts.push(node.innerText);
    }
    for (const name of ["aria-label", "title", "placeholder"]) {
      if (node.getAttribute(name)) texts.push(node.getAttribute(name));
    }
  }
  return texts.map((text) => text.replace(/\\s+/g, " ").trim()).filter(Boolean);
}"""


def english_patterns(language: str) -> dict[str, re.Pattern[str]]:
    """The English messages that ``language`` translates differently, as whole-text patterns
    (markup dropped, a parameter matches any text)."""
    patterns = {}
    for text, translated in catalogue(language).translations.items():
        if translated == text:
            continue
        plain = " ".join(re.sub(r"<[^>]+>", "", text).split())
        parts = [re.escape(part) for part in re.split(r"%\(\w+\)s", plain)]
        patterns[text] = re.compile(".+?".join(parts))
    return patterns


def untranslated(page, patterns: dict[str, re.Pattern[str]]) -> set[str]:
    """The English messages whose text a visible element, label or the title shows as a whole."""
    texts = page.evaluate(_PAGE_TEXTS)
    return {text for text, pattern in patterns.items() if any(pattern.fullmatch(shown) for shown in texts)}


def answers_for(query: dict, human: SimulatedHuman = HUMAN) -> list[str]:
    """The answer buttons (data-answer) that give the simulated human's answer, in order."""
    kind = query["kind"]
    if kind == "episode_gate":
        return ["start-episode"]
    answer = human.answer(query_from_json(query))
    warning = ["warning" if getattr(answer, "warning", False) else "no-warning"]
    if kind == "hypothetical":
        return warning
    preference = {Preference.FIRST: "first", Preference.SECOND: "second"}.get(answer.preference)
    if preference is None:
        preference = {"pair": "either" if answer.preference is Preference.EQUAL else "neither"}.get(kind, "none")
    return [preference, *warning] if kind == "justified_pair" else [preference]


def short_session_url(server, language: str) -> str:
    engine = make_engine(server.database_url)
    try:
        manager = SessionManager(make_session_factory(engine))
        token, _ = manager.create_session(
            study_name=f"short ({language})", grid=GridMap.from_ascii(SHORT_MAP), seed=SHORT_SEED, language=language
        )
    finally:
        engine.dispose()
    return f"{server.base_url}/s/{token}"


def check_the_answers_can_be_tapped(page, kind: str, where: str) -> None:
    shown = set(page.eval_on_selector_all("#answers [data-answer]", "nodes => nodes.map(n => n.dataset.answer)"))
    assert shown == KEYBOARD_ANSWERS[kind], f"{where}: buttons {shown} for the keys {KEYBOARD_ANSWERS[kind]}"
    enabled = "#answers [data-answer]:not([disabled])"
    assert_tappable(page, enabled, where)


def play(page, server, token: str, *, touch: bool, each_question=None) -> set[str]:
    """Start at the instructions and answer until the completion view; returns the kinds seen."""
    page.wait_for_function("() => document.body.dataset.view === 'instructions'")
    assert_fits_width(page, "instructions")
    assert_tappable(page, "#start-button", "instructions")
    page.tap("#start-button") if touch else page.keyboard.press("Enter")
    kinds = train(page, server, token, touch=touch, each_question=each_question)
    assert_fits_width(page, "completion")
    assert_tappable(page, "#copy-code, #show-me", "completion")
    return kinds


def next_question(page, previous_seq: int | None) -> dict | None:
    """Wait until the training page accepts input for a new question; None once it has left the
    training (for the completion view, or a study's questionnaire)."""
    page.wait_for_function("() => ['training', 'completion', 'questionnaire'].includes(document.body.dataset.view)")
    if page.evaluate("document.body.dataset.view") == "training":
        page.wait_for_function(
            "prev => document.body.dataset.view !== 'training' ||"
            " (document.body.dataset.ready === '1' && document.body.dataset.seq !== String(prev))",
            arg=-1 if previous_seq is None else previous_seq,
            timeout=30_000,
        )
    if page.evaluate("document.body.dataset.view") != "training":
        return None
    return {"seq": int(page.evaluate("document.body.dataset.seq"))}


def train(page, server, token: str, *, touch: bool, each_question=None, human=HUMAN) -> set[str]:
    """Answer the training's questions as ``human`` until the page leaves the training; returns
    the kinds seen."""
    kinds, seq, answered = set(), None, 0
    while (shown := next_question(page, seq)) is not None:
        query = httpx.get(f"{server.base_url}/api/sessions/{token}", timeout=60).json()["query"]
        where = f"question {query['seq']} ({query['kind']})"
        assert_fits_width(page, where)
        check_the_answers_can_be_tapped(page, query["kind"], where)
        if each_question is not None:
            each_question(where)
        for answer in answers_for(query, human):
            if touch:
                page.tap(f'#answers [data-answer="{answer}"]')
            else:
                page.keyboard.press(KEYS[answer])
        kinds.add(query["kind"])
        seq = shown["seq"]
        answered += 1
        assert answered < 200, "the session should have finished long ago"
    return kinds


@pytest.mark.parametrize("device", [PHONE, LAPTOP], ids=["phone-390px-touch", "laptop-keyboard"])
def test_a_short_session_fits_the_screen_and_every_answer_has_a_button(server, browser, device):
    context = browser.new_context(reduced_motion="reduce", **device)
    try:
        page = context.new_page()
        url = short_session_url(server, "en")
        page.goto(url)
        kinds = play(page, server, token_of(url), touch=device is PHONE)
        assert "justified_pair" in kinds
    finally:
        context.close()


def test_a_german_study_walks_its_participant_through_in_german_by_touch(server, browser, screenshot_dir):
    patterns = english_patterns("de")
    context = browser.new_context(reduced_motion="reduce", locale="de-DE", **PHONE)
    try:
        page = context.new_page()
        # the check finds English where there is English: an English study's instructions
        page.goto(short_session_url(server, "en"))
        page.wait_for_function("() => document.body.dataset.view === 'instructions'")
        assert "How this study works" in untranslated(page, patterns)

        url = server.jpal("link", "--algorithm", "jpal-ha", "--seed", "2", "--study", "Studie", "--language", "de")
        url = url.strip()
        page.goto(url)
        page.wait_for_function("() => document.body.dataset.view === 'instructions'")
        assert page.evaluate("document.documentElement.lang") == "de"
        assert untranslated(page, patterns) == set(), "instructions"
        page.screenshot(path=str(screenshot_dir / "instructions-de-phone.png"), full_page=True)

        def no_english(where: str) -> None:
            left = untranslated(page, patterns)
            assert left == set(), f"{where}: English on the German page: {left}"

        kinds = play(page, server, token_of(url), touch=True, each_question=no_english)
        assert kinds == set(KEYBOARD_ANSWERS) - {"pair"}  # JPAL-HA asks every kind but Parenting's pair
        no_english("completion")
        page.screenshot(path=str(screenshot_dir / "completion-de-phone.png"), full_page=True)
    finally:
        context.close()
    engine = make_engine(server.database_url)
    with engine.connect() as db:
        status = db.scalar(
            select(ParticipantSession.status).where(ParticipantSession.token_hash == hash_token(token_of(url)))
        )
    engine.dispose()
    assert status == "finished"
