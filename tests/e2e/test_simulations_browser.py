"""An experimenter launches a simulation run from the dashboard in chromium, against `jpal serve`:
the run's page follows its progress by polling (static/job-progress.js and analysis.js) and
reloads itself when the run has ended, showing the finished run."""

from __future__ import annotations

from tests.e2e.test_dashboard_browser import PASSWORD, USERNAME, VIEWPORT, create_user

# The page that loaded while the run was going has the marker; the one the poller reloaded has not.
RELOADED_FINISHED = """() => {
  const progress = document.querySelector("[data-run-progress]");
  return window.beforeReload === undefined && progress !== null && progress.dataset.status === "finished";
}"""


def test_a_launched_run_is_followed_until_it_ends_and_its_page_reloads(server, browser):
    create_user(server)
    context = browser.new_context(viewport=VIEWPORT)
    page = context.new_page()
    try:
        page.goto(f"{server.base_url}/dashboard")
        page.fill("#username", USERNAME)
        page.fill("#password", PASSWORD)
        page.get_by_role("button", name="Log in").click()
        page.wait_for_url(f"{server.base_url}/dashboard")
        page.goto(f"{server.base_url}/dashboard/simulations")
        page.select_option("select[name=algorithm]", "parenting")
        page.fill("input[name=trials]", "20")
        page.fill("input[name=seed]", "3")
        page.get_by_role("button", name="Launch").click()
        page.wait_for_url("**/dashboard/simulations/*")
        progress = page.locator("[data-run-progress]")
        assert progress.get_attribute("data-status") in ("queued", "running")
        assert progress.get_attribute("data-reload") == "true"
        page.evaluate("window.beforeReload = true")

        page.wait_for_function(RELOADED_FINISHED, timeout=300_000)
        assert page.locator("[data-role=count]").text_content() == "20 / 20"
        assert page.locator("[data-role=status]").text_content() == "finished"
        assert page.get_by_text("The run is not finished").count() == 0
    finally:
        context.close()
