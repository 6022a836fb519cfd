"""Participant-facing text: how the pages and scripts ask for it, in the study's language.

Every participant-facing string is written in English in the source and passed through one
function: ``_("text", name=value)`` in the templates and ``t("text", {name: value})`` in
static/*.js (static/messages.js). The English text is the message's key; ``%(name)s`` marks a
parameter. A page gives the script its language's translations as JSON (``ui_messages``).

This module is the seam a message catalogue plugs into; until a study's language has one, the
English text is shown as written.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

Gettext = Callable[..., str]


def english(text: str, **params: Any) -> str:
    """The English text itself, with its ``%(name)s`` parameters filled in."""
    return text % params if params else text


def page_messages(language: str = "en") -> dict[str, Any]:
    """The template context a participant-facing page needs: ``_`` and ``ui_messages``."""
    return {"_": english, "ui_messages": {}, "language": language}
