"""Layout checks for Playwright pages: no horizontal overflow, and answers that a finger can reach.

``assert_fits_width(page)`` fails if the document is wider than the viewport (a phone would scroll
sideways or cut content off) and names the elements that stick out. ``assert_tappable(page,
selector)`` fails unless every element matched is visible, inside the viewport's width, enabled
and at least ``MIN_TARGET_PX`` square.
"""

from __future__ import annotations

from typing import Any

# WCAG 2.2's enhanced target size (2.5.5): 44 CSS pixels each way.
MIN_TARGET_PX = 44

_OVERFLOW = """(width) => {
  const outside = [];
  for (const node of document.body.querySelectorAll("*")) {
    const box = node.getBoundingClientRect();
    if (box.width > 0 && box.right > width + 0.5) {
      const name = node.tagName.toLowerCase() + (node.id ? "#" + node.id : "");
      outside.push(`${name}.${node.className.baseVal ?? node.className} right=${Math.round(box.right)}`);
    }
  }
  return {scroll: document.documentElement.scrollWidth, inner: window.innerWidth, outside: outside.slice(0, 8)};
}"""

_TARGETS = """(selector) => Array.from(document.querySelectorAll(selector)).map((node) => {
  const box = node.getBoundingClientRect();
  return {
    name: node.dataset.answer || node.id || node.textContent.trim().slice(0, 40),
    width: box.width, height: box.height, left: box.left, right: box.right,
    visible: node.checkVisibility(), disabled: Boolean(node.disabled),
  };
})"""


def assert_fits_width(page: Any, where: str = "") -> None:
    """The page is no wider than its viewport (no sideways scrolling, nothing cut off). The width
    is the one the page was opened with: a mobile browser zooms out to show a page that is too wide,
    and then reports the wider width as its window's."""
    width = page.viewport_size["width"]
    found = page.evaluate(_OVERFLOW, width)
    assert found["scroll"] <= width and found["inner"] <= width, (
        f"{where or page.url}: the page is {found['scroll']} px wide in a {width} px viewport"
        f" (window {found['inner']} px); sticking out: {found['outside']}"
    )


def tap_targets(page: Any, selector: str) -> list[dict[str, Any]]:
    """Position, size and state of every element matching ``selector``."""
    return list(page.evaluate(_TARGETS, selector))


def assert_tappable(page: Any, selector: str, where: str = "") -> list[str]:
    """Every element matching ``selector`` can be tapped; returns their names (data-answer or id)."""
    width = page.viewport_size["width"]
    targets = tap_targets(page, selector)
    assert targets, f"{where}: nothing matches {selector}"
    for target in targets:
        assert target["visible"] and not target["disabled"], f"{where}: {target['name']} is hidden or disabled"
        assert target["left"] >= 0 and target["right"] <= width, f"{where}: {target['name']} is outside {width} px"
        assert min(target["width"], target["height"]) >= MIN_TARGET_PX, f"{where}: {target['name']} is too small"
    return [target["name"] for target in targets]
