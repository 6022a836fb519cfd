"""The experimenter's consent and debrief texts, from Markdown to HTML that is safe to put into
the participant's page: raw HTML in the text is not passed through but shown as text, and links
to anything but http(s) and mailto addresses are not made (markdown-it-py's CommonMark with
``html`` off)."""

from __future__ import annotations

from functools import lru_cache
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from markdown_it import MarkdownIt

SAFE_SCHEMES = ("http://", "https://", "mailto:")


@lru_cache(maxsize=1)
def _renderer() -> MarkdownIt:
    from markdown_it import MarkdownIt  # only once a text is rendered: not when the server starts

    renderer = MarkdownIt("commonmark", {"html": False, "linkify": False, "typographer": False})
    default_validate = renderer.validateLink

    def validate_link(url: str) -> bool:
        # markdown-it already refuses javascript:, vbscript:, file: and most data:; a relative
        # link or a fragment stays, any other scheme goes
        lowered = url.strip().lower()
        scheme_like = ":" in lowered.split("/", 1)[0]
        return default_validate(url) and (not scheme_like or lowered.startswith(SAFE_SCHEMES))

    renderer.validateLink = validate_link  # type: ignore[method-assign]
    return renderer


def render_markdown(text: str) -> str:
    """Safe HTML for ``text`` (CommonMark; raw HTML shown as text)."""
    return _renderer().render(text) if text.strip() else ""
