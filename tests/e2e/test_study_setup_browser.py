"""An experimenter sets a study up by keyboard in chromium, against `jpal serve`: the grouped
study form with its protocol editor (the example protocol round-trips to the same JSON, the
server's messages as you type), the study page's monitor at 1280 px, the edit page and the
preview as a participant; axe-core finds no violation on the form, the edit page and the
preview. Screenshots go to test-output/screenshots/setup-*.png."""

from __future__ import annotations

import json
import re

from axe_playwright_python.sync_playwright import Axe
from sqlalchemy import create_engine, select

from app.db.models import ParticipantSession
from app.services.participant.protocol.spec import EXAMPLE_PROTOCOL
from app.services.simulation.bot import play
from tests.e2e.layout import assert_fits_width
from tests.e2e.test_dashboard_browser import PASSWORD, USERNAME, create_user

VIEWPORT = {"width": 1280, "height": 800}
AXE = Axe()


def no_violations(page, where: str) -> int:
    results = AXE.run(page)
    assert results.violations_count == 0, f"{where}: {results.generate_report()}"
    return results.violations_count


def protocol_json(page) -> dict:
    return json.loads(page.input_value("#protocol"))


def wait_status(page, text: str) -> str:
    page.wait_for_function(
        "(text) => document.getElementById('protocol-status').textContent.includes(text)", arg=text, timeout=15_000
    )
    return page.locator("#protocol-status").inner_text()


def key_to(page, selector: str, *keys: str) -> None:
    """Focus ``selector`` (as Tab would) and press ``keys`` there."""
    page.focus(selector)
    for key in keys:
        page.keyboard.press(key)


def type_into(page, selector: str, text: str) -> None:
    page.focus(selector)
    page.keyboard.press("Control+A")
    page.keyboard.type(text)


def test_an_experimenter_sets_a_study_up_by_keyboard(server, browser, screenshot_dir):
    create_user(server)
    context = browser.new_context(viewport=VIEWPORT)
    page = context.new_page()
    axe_counts: dict[str, int] = {}
    try:
        page.goto(f"{server.base_url}/login?next=/dashboard/studies/new")
        type_into(page, "#username", USERNAME)
        type_into(page, "#password", PASSWORD)
        page.keyboard.press("Enter")
        page.wait_for_url(f"{server.base_url}/dashboard/studies/new")

        # 1. the form: one labelled field per line, grouped, with the Prolific hint
        groups = page.locator("fieldset.group > legend").all_inner_texts()
        assert [g.split(":")[0] for g in groups] == [
            "Design",
            "Participants",
            "Recruitment",
            "Robot in the loop (optional, docs/robot.md)",
        ]
        assert "For Prolific, set these" in page.inner_text("#prolific-hint")
        assert_fits_width(page, "the study form")
        type_into(page, "#name", "Setup study")
        key_to(page, "#algorithm-jpal", "Space")
        type_into(page, "#links", "2")
        type_into(page, "#description", "Teach the agent to cross the island.")

        # 2. the protocol editor: the example in, the same JSON out
        key_to(page, "#protocol-use-example", "Enter")
        assert protocol_json(page) == EXAMPLE_PROTOCOL
        wait_status(page, "The protocol is valid.")
        assert "<strong>demonstration</strong>" in page.inner_html("#protocol-consent-text-preview")
        key_to(page, "#page-practice", "Space")
        assert protocol_json(page)["pages"]["practice"] is False
        key_to(page, "#page-practice", "Space")
        key_to(page, "#protocol-add-kind", "End")  # free text, the last kind
        key_to(page, "#protocol-add-item", "Enter")
        assert page.evaluate("() => document.activeElement.id") == "item-5-id"
        page.keyboard.type("age_text")
        page.keyboard.press("Tab")
        page.keyboard.type("How old are you?")
        added = protocol_json(page)["questionnaire"][-1]
        assert added == {
            "type": "text",
            "id": "age_text",
            "text": "How old are you?",
            "required": False,
            "max_length": 500,
        }
        key_to(page, 'button[aria-label="Move item 5 up"]', "Enter")
        assert [i.get("id") for i in protocol_json(page)["questionnaire"]] == [
            None,
            "understood",
            "device",
            "age_text",
            "comments",
        ]
        key_to(page, 'button[aria-label="Move item 4 down"]', "Enter")
        key_to(page, 'button[aria-label="Remove item 5"]', "Enter")
        assert protocol_json(page) == EXAMPLE_PROTOCOL  # round trip: the same JSON
        wait_status(page, "The protocol is valid.")
        type_into(page, "#item-2-id", "Bad id")
        shown = wait_status(page, "Protocol:")
        assert "questionnaire item 2 ('Bad id'): id is 1 to 40 characters" in shown
        type_into(page, "#item-2-id", "understood")
        wait_status(page, "The protocol is valid.")
        page.screenshot(path=str(screenshot_dir / "setup-form.png"), full_page=True)
        page.locator("#protocol-editor").screenshot(path=str(screenshot_dir / "setup-editor.png"))
        axe_counts["form"] = no_violations(page, "the study form")

        # a JSON typo: the server's message as you type, and the same one on submit
        page.focus("#protocol")
        page.keyboard.press("Control+End")
        page.keyboard.type(",")
        typed = wait_status(page, "not valid JSON")
        key_to(page, "button.primary[type=submit]", "Enter")
        page.wait_for_selector("#form-errors")
        listed = page.inner_text("#form-errors li")
        assert listed.startswith("Protocol: not valid JSON") and listed.split(": ", 1)[1] in typed
        page.focus("#protocol")
        page.keyboard.press("Control+End")
        page.keyboard.press("Backspace")
        wait_status(page, "The protocol is valid.")
        key_to(page, "button.primary[type=submit]", "Enter")
        page.wait_for_selector("#new-links")
        links = page.input_value("#new-links").split()
        key_to(page, "text=Back to the study", "Enter")
        page.wait_for_url(re.compile(r"/dashboard/studies/\d+$"))
        study_url = page.url

        # 3. the study page at 1280 px: no sideways scroll, the Actions column in view
        page.wait_for_function("() => Number(document.getElementById('monitor').dataset.updates || 0) >= 1")
        assert_fits_width(page, "the study page")
        actions = page.locator("table.monitor thead th").last
        assert (
            actions.inner_text() == "Actions" and actions.bounding_box()["x"] + actions.bounding_box()["width"] <= 1280
        )
        page.screenshot(path=str(screenshot_dir / "setup-study.png"), full_page=True)

        # 4. the edit page, before any answer: a design change goes through and is logged
        key_to(page, "#edit-study", "Enter")
        page.wait_for_url("**/edit")
        assert page.input_value("#name") == "Setup study" and protocol_json(page) == EXAMPLE_PROTOCOL
        wait_status(page, "The protocol is valid.")
        axe_counts["edit page"] = no_violations(page, "the edit page")
        page.screenshot(path=str(screenshot_dir / "setup-edit.png"), full_page=True)
        key_to(page, "#setting", "End")  # relaxed
        type_into(page, "#protocol-consent-text", "## Consent\n\nYou may stop at any time.")
        wait_status(page, "The protocol is valid.")
        key_to(page, "button.primary[type=submit]", "Enter")
        page.wait_for_url(re.compile(r"/dashboard/studies/\d+#changes$"))
        log = page.inner_text("#change-log")
        assert "setting" in log and "protocol" in log and USERNAME in log

        # 5. the preview: the participant pages of the current settings, out of the data
        key_to(page, "#preview-button", "Enter")
        page.wait_for_url("**/s/*")
        page.wait_for_function("() => document.body.dataset.view === 'consent'")
        assert "You may stop at any time." in page.inner_text("body")
        axe_counts["preview"] = no_violations(page, "the preview (consent page)")
        page.screenshot(path=str(screenshot_dir / "setup-preview.png"), full_page=True)
        page.goto(study_url)
        assert page.locator("#previews tr[data-preview]").count() == 1
        assert page.locator("#monitor-rows tr[data-session]").count() == 2  # the two links, not the preview
        engine = create_engine(server.database_url)
        with engine.connect() as db:
            previews = db.execute(select(ParticipantSession.setting).where(ParticipantSession.preview)).all()
        engine.dispose()
        assert [row.setting for row in previews] == ["relaxed"]
        key_to(page, "#delete-previews", "Enter")
        page.wait_for_url("**#previews")
        assert page.locator("#previews tr[data-preview]").count() == 0

        # 6. after a participant's first answer: the design is refused with the field named
        play(links[0], max_answers=2)
        key_to(page, "#edit-study", "Enter")
        page.wait_for_selector("#launched-note")
        assert page.locator(".hint.locked").count() >= 8
        axe_counts["edit page, launched"] = no_violations(page, "the edit page after the first answer")
        key_to(page, "#setting", "Home")  # back to conservative: refused
        type_into(page, "#description", "Teach the agent to cross the island safely.")
        key_to(page, "button.primary[type=submit]", "Enter")
        page.wait_for_selector("#form-errors")
        assert page.locator("#form-errors li").all_inner_texts() == [
            "Setting: cannot change once a participant has answered: it changes what the data mean"
            " (make a new study for the new design; texts, redirects, codes, quota and inactivity stay editable)"
        ]
        page.screenshot(path=str(screenshot_dir / "setup-edit-refused.png"), full_page=False)
        axe_counts["edit page, refused"] = no_violations(page, "the edit page with the refusal")
        key_to(page, "#setting", "End")  # relaxed again: only the instructions change
        key_to(page, "button.primary[type=submit]", "Enter")
        page.wait_for_url(re.compile(r"/dashboard/studies/\d+#changes$"))
        assert "safely" in page.inner_text("#study-settings")
    finally:
        (screenshot_dir / "setup-axe.json").write_text(json.dumps(axe_counts) + "\n")
        context.close()
