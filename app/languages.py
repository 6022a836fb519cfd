"""The languages a study can run in, and their message catalogues (locales/, docs/translating.md).

Participant-facing text is written in English in the source (the message id) and translated by a
gettext catalogue per language: ``locales/<language>/LC_MESSAGES/messages.po``, made and updated
by ``make messages`` (Babel). English needs none. The .po files are read with Babel when a
language is first used, not compiled to .mo files: there is no build step to forget (an editable
install, a wheel and a container read the same file the translator edited), and the catalogue is
small enough that parsing it takes milliseconds once per process.

A translation marked fuzzy (Babel's guess after the English changed) counts as missing, as in
gettext: the English text is shown until a translator confirms it.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from pathlib import Path

from babel import Locale, UnknownLocaleError
from babel.messages.pofile import read_po

from app.resources import locales_dir

SOURCE_LANGUAGE = "en"
CATALOGUE_DOMAIN = "messages"


def N_(text: str) -> str:
    """Mark ``text`` for the catalogue without translating it here: the page that shows it does
    (e.g. a message the API sends in English, which static/participant.js translates with t())."""
    return text


@dataclass(frozen=True)
class Catalogue:
    """One language's translations: English message id -> translated text, and where each
    message id is used (source paths, as the extraction wrote them)."""

    language: str
    translations: dict[str, str]
    locations: dict[str, tuple[str, ...]]

    def translate(self, text: str) -> str:
        return self.translations.get(text) or text


def _po_path(language: str) -> Path:
    return locales_dir() / language / "LC_MESSAGES" / f"{CATALOGUE_DOMAIN}.po"


@cache
def shipped_languages() -> tuple[str, ...]:
    """English and every language with a catalogue in locales/, sorted (English first)."""
    found = sorted(path.parent.parent.name for path in locales_dir().glob(f"*/LC_MESSAGES/{CATALOGUE_DOMAIN}.po"))
    return (SOURCE_LANGUAGE, *(language for language in found if language != SOURCE_LANGUAGE))


def language_name(language: str) -> str:
    """How the dashboard names a language: its English name and its own, e.g. "German (Deutsch)"."""
    try:
        locale = Locale.parse(language)
    except (ValueError, UnknownLocaleError):  # not a code Babel knows: the code itself
        return language
    english, native = locale.get_display_name("en"), locale.get_display_name(language)
    return str(english) if english == native else f"{english} ({native})"


@cache
def catalogue(language: str) -> Catalogue:
    """The catalogue of a shipped language (English: an empty one, the text is its own)."""
    if language not in shipped_languages():
        raise ValueError(f"no catalogue for language {language!r}; shipped: {', '.join(shipped_languages())}")
    if language == SOURCE_LANGUAGE:
        return Catalogue(language, {}, {})
    with _po_path(language).open("rb") as po_file:
        entries = read_po(po_file, locale=language, domain=CATALOGUE_DOMAIN)
    translations: dict[str, str] = {}
    locations: dict[str, tuple[str, ...]] = {}
    for message in entries:
        if not message.id or not isinstance(message.id, str):  # the header; plural forms are not used
            continue
        locations[message.id] = tuple(path for path, _line in message.locations)
        if message.string and not message.fuzzy:
            translations[message.id] = str(message.string)
    return Catalogue(language, translations, locations)
