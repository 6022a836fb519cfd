"""An experimenter plans a study from the dashboard in chromium, against `jpal serve`: the
"Plan a study" page from the navigation, a tiny plan started, its progress shown while it runs in
the background, then its table and plot; a bad field is named; axe-core finds no violation on the
form or on the finished plan's page."""

from __future__ import annotations

import httpx

from tests.e2e.test_accessibility_browser import axe_violations
from tests.e2e.test_dashboard_browser import PASSWORD, USERNAME, VIEWPORT, create_user

RUNNING_WITH_A_STAGE = """() => {
  const progress = document.querySelector("[data-plan-progress]");
  const stage = progress.querySelector("[data-role=stage]").textContent;
  const named = /^stage [1-3] of 3: (pool parenting|pool jpal-ha|studies)$/;
  return progress.dataset.status === "running" && named.test(stage);
}"""


def test_an_experimenter_plans_a_study_and_sees_its_progress_and_result(server, browser, screenshot_dir):
    create_user(server)
    context = browser.new_context(viewport=VIEWPORT, bypass_csp=True)  # bypass_csp: axe-core is the test's
    page = context.new_page()
    try:
        page.goto(f"{server.base_url}/dashboard")
        page.fill("#username", USERNAME)
        page.fill("#password", PASSWORD)
        page.get_by_role("button", name="Log in").click()
        page.wait_for_url(f"{server.base_url}/dashboard")
        page.get_by_role("link", name="Plan a study").click()
        page.wait_for_url("**/dashboard/plans")
        assert axe_violations(page, "plan form") == []

        # a bad field: the page comes back (422) naming it, the other fields as they were sent
        page.fill("input[name=sizes]", "1,8")
        with page.expect_response("**/dashboard/plans") as sent:
            page.get_by_role("button", name="Start the plan").click()
        assert sent.value.status == 422
        assert page.locator("#plan-error").text_content().startswith("sizes: must be within [2,")
        assert page.locator("input[name=sizes]").input_value() == "1,8"

        # a tiny plan: 4 oracle trials per arm, 2 sizes, 200 virtual studies each
        page.fill("input[name=sizes]", "2,4")
        page.check("input[name=counters][value=human_questions]")
        page.fill("input[name=pool_trials]", "4")
        page.fill("input[name=studies]", "200")
        page.fill("input[name=rate]", "12")
        page.get_by_role("button", name="Start the plan").click()
        page.wait_for_url("**/dashboard/plans/*")
        plan_id = page.url.rsplit("/", 1)[1]
        # the progress while it runs: a stage and its count, from the polled status
        page.wait_for_function(RUNNING_WITH_A_STAGE, timeout=180_000)
        assert httpx.get(f"{server.base_url}/health", timeout=5).status_code == 200  # the server answers meanwhile
        page.screenshot(path=str(screenshot_dir / "plan-progress.png"))
        page.wait_for_selector("#plan-result", timeout=600_000)  # the page reloads when the plan ends
        rows = page.locator("table.plan-table tbody tr")
        assert rows.count() == 4
        first = [cell.strip() for cell in rows.nth(0).locator("td").all_text_contents()]
        assert first[:3] == ["deaths", "parenting vs jpal-ha", "2"]
        assert first[5].endswith("/ 200")
        assert page.locator("[data-role=status]").text_content() == "finished"
        assert page.locator("ul.plan-summary li").count() == 2
        plot = httpx.get(f"{server.base_url}/dashboard/plans/{plan_id}/plot.png", cookies=_cookies(context))
        assert plot.status_code == 200 and plot.content[:8] == b"\x89PNG\r\n\x1a\n"
        assert page.evaluate("document.querySelector('img.plan-plot').naturalWidth") > 0
        page.screenshot(path=str(screenshot_dir / "plan-result.png"), full_page=True)
        assert axe_violations(page, "plan result") == []
    finally:
        context.close()


def _cookies(context) -> dict[str, str]:
    return {cookie["name"]: cookie["value"] for cookie in context.cookies()}
