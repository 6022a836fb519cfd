"""/docs works offline under the strict CSP: chromium, with every request to another origin
refused, opens it on a real `jpal serve` and Swagger UI lists the participant routes."""

from __future__ import annotations

from urllib.parse import urlsplit

PARTICIPANT_ROUTES = [
    ("get", "/api/sessions/{token}"),
    ("post", "/api/sessions/{token}/answers"),
    ("get", "/s/{token}"),
]


def test_docs_lists_the_participant_routes_from_our_own_origin(server, page, screenshot_dir) -> None:
    own = urlsplit(server.base_url).netloc
    elsewhere: list[str] = []

    def only_our_origin(route) -> None:
        if urlsplit(route.request.url).netloc == own:
            route.continue_()
        else:  # an offline lab: a CDN is not there
            elsewhere.append(route.request.url)
            route.abort()

    page.route("**/*", only_our_origin)
    console_errors: list[str] = []
    page.on("console", lambda message: console_errors.append(message.text) if message.type == "error" else None)
    response = page.goto(f"{server.base_url}/docs")
    assert response is not None and response.status == 200
    assert "script-src 'self'" in response.headers["content-security-policy"]
    page.wait_for_selector(".opblock-summary-path", timeout=60_000)
    listed = page.eval_on_selector_all(
        ".opblock",
        """blocks => blocks.map(block => [
            block.querySelector('.opblock-summary-method').textContent.trim().toLowerCase(),
            block.querySelector('.opblock-summary-path').getAttribute('data-path'),
        ])""",
    )
    for route in PARTICIPANT_ROUTES:
        assert list(route) in listed, listed
    page.screenshot(path=str(screenshot_dir / "api-docs.png"))
    assert elsewhere == []
    assert not [error for error in console_errors if "Content Security Policy" in error], console_errors
