"""The whole protocol of a German study in chromium on a 390-px phone, by touch: the entry link
with a Prolific id, consent, instructions, practice (a wrong answer explained), a short training,
the questionnaire with the NASA-TLX (its missing answers and a refused value named), the debrief and the entry link
again ("already completed"). Every page is in German (no English message of the catalogue is
visible) and no wider than the phone."""

from __future__ import annotations

import json
from urllib.parse import urlsplit

import httpx
from sqlalchemy import select

from app.core.oracle import SimulatedHuman
from app.db.engine import make_engine
from app.db.models import ParticipantSession
from app.services.participant import hash_token
from app.services.participant.protocol.spec import TLX_IDS
from tests.e2e.layout import assert_fits_width
from tests.e2e.test_language_and_layout_browser import PHONE, english_patterns, train, untranslated
from tests.e2e.test_participant_browser import token_of
from tests.e2e.test_protocol_browser import SMALL_MAP, answer_keys, press_or_tap, wait_view, wrong_keys
from tests.e2e.test_study_entry import entry_study

PID = "5f0c1d2e3a4b5c6d7e8f9a0b"
# What an experimenter of a German study writes: the texts are theirs, shown as written.
GERMAN_PROTOCOL = {
    "pages": {"consent": True, "instructions": True, "practice": True, "questionnaire": True, "debrief": True},
    "consent_text": "## Einwilligung\n\nSie bringen einem kleinen Agenten bei, eine Insel zu überqueren.",
    "debrief_text": "Danke! Der Agent hat nur aus Ihren Antworten gelernt.",
    "questionnaire": [
        {"type": "nasa_tlx"},
        {
            "type": "likert",
            "id": "verstanden",
            "text": "Ich habe verstanden, wonach der Agent gefragt hat.",
            "points": 5,
            "low": "Stimme gar nicht zu",
            "high": "Stimme voll zu",
        },
    ],
}


def test_a_german_study_is_walked_from_its_entry_link_to_the_debrief_in_german_on_a_phone(
    server, browser, screenshot_dir
):
    patterns = english_patterns("de")
    join = entry_study(
        server,
        "Inselstudie",
        language="de",
        map_art="\n".join(SMALL_MAP.art),
        seed_policy="fixed",
        seeds="2",
        protocol=json.dumps(GERMAN_PROTOCOL),
    )
    context = browser.new_context(reduced_motion="reduce", locale="de-DE", **PHONE)
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda error: errors.append(str(error)))

    def in_german(where: str) -> None:
        left = untranslated(page, patterns)
        assert left == set(), f"{where}: English on the German page: {left}"
        assert_fits_width(page, where)

    try:
        page.goto(f"{join}?PROLIFIC_PID={PID}")
        wait_view(page, "consent")
        token = token_of(urlsplit(page.url).path)
        assert page.evaluate("document.documentElement.lang") == "de"
        in_german("consent")
        page.tap("#consent-agree")

        wait_view(page, "instructions")
        in_german("instructions")
        page.tap("#start-button")

        wait_view(page, "practice")
        questions = httpx.get(f"{server.base_url}/api/sessions/{token}/protocol", timeout=30).json()["practice"]
        for number, question in enumerate(questions):
            page.wait_for_function("n => document.body.dataset.practice === n", arg=str(number))
            in_german(f"practice question {number + 1}")
            if number == 0:  # a wrong answer, explained in German
                press_or_tap(page, True, wrong_keys(question), "#practice-answers")
                page.wait_for_function("() => document.body.dataset.practiceFeedback === 'warning'")
                assert "Wasser" in page.text_content("#practice-feedback")
                in_german("practice: a wrong answer explained")
            press_or_tap(page, True, answer_keys(question), "#practice-answers")
            page.wait_for_function("() => document.body.dataset.practiceFeedback === 'success'")
            in_german(f"practice question {number + 1} answered")
            page.tap("#practice-next")

        wait_view(page, "training")
        train(page, server, token, touch=True, each_question=in_german, human=SimulatedHuman(SMALL_MAP))

        wait_view(page, "questionnaire")
        in_german("questionnaire")
        page.tap("#questionnaire-submit")  # nothing answered: each item says so, in German
        page.wait_for_selector("#q-error-tlx_mental:not([hidden])")
        in_german("questionnaire with its missing answers")
        for item in TLX_IDS:
            page.tap(f"#q-input-{item}")
            page.wait_for_selector(f'#q-input-{item}[data-untouched="0"]')
        page.tap('#q-verstanden label:has(input[value="4"])')
        # a value the server refuses (the slider pushed past its end): its reason, in German, at the item
        slider = "document.getElementById('q-input-tlx_mental')"
        page.evaluate(f"{slider}.max = '200'; {slider}.value = '150'")
        page.tap("#questionnaire-submit")
        page.wait_for_selector("#q-error-tlx_mental:not([hidden])")
        assert "0 bis 100" in page.text_content("#q-error-tlx_mental")
        in_german("questionnaire with a value the server refused")
        page.evaluate(f"{slider}.max = '100'; {slider}.value = '50'")
        page.screenshot(path=str(screenshot_dir / "questionnaire-de-phone.png"), full_page=True)
        page.tap("#questionnaire-submit")

        wait_view(page, "completion")
        page.wait_for_function("() => document.body.dataset.debrief === 'done'", timeout=60_000)
        in_german("debrief")
        page.screenshot(path=str(screenshot_dir / "debrief-de-phone.png"), full_page=True)

        page.goto(f"{join}?PROLIFIC_PID={PID}")  # the same recruit again: already completed
        page.wait_for_selector("body[data-entry='completed']")
        in_german("entry link, already completed")
        assert not errors
    finally:
        context.close()
    engine = make_engine(server.database_url)
    with engine.connect() as db:
        session = db.execute(
            select(
                ParticipantSession.status, ParticipantSession.consent_choice, ParticipantSession.questionnaire_at
            ).where(ParticipantSession.token_hash == hash_token(token))
        ).one()
    engine.dispose()
    assert session.status == "finished" and session.consent_choice == "agreed" and session.questionnaire_at
