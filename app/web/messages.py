"""Participant-facing text: how the pages and scripts ask for it, in the study's language.

Every participant-facing string is written in English in the source and passed through one
function: ``_("text", name=value)`` in the templates and ``t("text", {name: value})`` in
static/*.js (static/messages.js). The English text is the message's key; ``%(name)s`` marks a
parameter. The catalogues are app/languages.py's (locales/, docs/translating.md).

In a template, a message is HTML (it may hold ``<strong>``), as with Jinja's own i18n extension
under autoescaping: the translation is trusted markup from the repository's catalogue, and every
parameter value is escaped. The scripts' messages are plain text (they are set as textContent);
a page gives its script the translations of those messages as JSON (``ui_messages``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

from markupsafe import Markup

from app.languages import SOURCE_LANGUAGE, Catalogue, catalogue, shipped_languages

Gettext = Callable[..., str]
logger = logging.getLogger(__name__)

# Where the scripts' messages come from: static/*.js, and the Python modules whose English
# messages the API sends and static/participant.js translates (marked with app.languages.N_).
_SCRIPT_SOURCES = ("static/", "app/")


def english(text: str, **params: Any) -> Markup:
    """The English text itself, with its ``%(name)s`` parameters filled in (escaped)."""
    return _fill(text, params)


def translator(language: str) -> Gettext:
    """The templates' ``_`` for a language: the catalogue's text (English if it has none)."""
    found = catalogue(language)

    def gettext(text: str, **params: Any) -> Markup:
        return _fill(found.translate(text), params)

    return gettext


def script_messages(language: str) -> dict[str, str]:
    """The translations static/*.js asks for with t(): English message id -> translated text."""
    found: Catalogue = catalogue(language)
    return {
        text: translated
        for text, translated in found.translations.items()
        if any(path.startswith(_SCRIPT_SOURCES) for path in found.locations.get(text, ()))
    }


def page_messages(language: str = SOURCE_LANGUAGE) -> dict[str, Any]:
    """The template context a participant-facing page needs: ``_``, ``ui_messages`` and the
    ``language`` (base.html's ``<html lang>``). A study whose language has no catalogue any more
    (one removed from locales/) gets English pages rather than none."""
    if language not in shipped_languages():
        logger.warning("no catalogue for language %r: the page is shown in English", language)
        language = SOURCE_LANGUAGE
    return {"_": translator(language), "ui_messages": script_messages(language), "language": language}


def _fill(text: str, params: dict[str, Any]) -> Markup:
    # the catalogue's own text, trusted markup (see the module docstring); parameters are escaped
    template = Markup(text)  # nosec B704
    return template % params if params else template
