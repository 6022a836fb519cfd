"""The message catalogues are complete and up to date with the sources (docs/translating.md).

The messages are extracted from the sources here the way `make messages` does (babel.cfg, the
Makefile's keywords) and compared with every shipped catalogue: a message without a translation,
a fuzzy one, or a catalogue that no longer matches the sources fails with what to do about it.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from babel.messages.extract import extract_from_dir
from babel.messages.frontend import parse_mapping_cfg
from babel.messages.pofile import read_po

from app.languages import SOURCE_LANGUAGE, shipped_languages
from app.resources import locales_dir

PROJECT_ROOT = Path(__file__).resolve().parents[2]
TRANSLATED = [language for language in shipped_languages() if language != SOURCE_LANGUAGE]
FIX = "run `make messages`, fill in the translations in locales/{language}/LC_MESSAGES/messages.po"
PLACEHOLDER = re.compile(r"%\((\w+)\)s")
TAG = re.compile(r"</?([a-z]+)[^>]*>")


def _keywords() -> dict[str, None]:
    """The Makefile's BABEL_KEYWORDS: the one list of the translating functions' names."""
    line = next(line for line in (PROJECT_ROOT / "Makefile").read_text().splitlines() if line.startswith("BABEL_"))
    return dict.fromkeys(re.findall(r"-k (\w+)", line))


def _source_messages() -> dict[str, set[str]]:
    """Every message id in the sources, with the files that use it."""
    with (PROJECT_ROOT / "babel.cfg").open() as config:
        method_map, options_map = parse_mapping_cfg(config)
    found: dict[str, set[str]] = {}
    for path, _line, message, _comments, _context in extract_from_dir(
        str(PROJECT_ROOT), method_map, options_map, keywords=_keywords()
    ):
        assert isinstance(message, str), f"{path}: a message is one string literal, not {message!r}"
        found.setdefault(message, set()).add(path)
    return found


@pytest.fixture(scope="module")
def source_messages() -> dict[str, set[str]]:
    return _source_messages()


def _catalogue(language: str):  # babel.messages.catalog.Catalog
    with (locales_dir() / language / "LC_MESSAGES" / "messages.po").open("rb") as po_file:
        return read_po(po_file, locale=language)


def test_a_german_catalogue_is_shipped():
    assert "de" in TRANSLATED


def test_the_sources_have_the_participant_pages_messages(source_messages):
    # the extraction sees each kind of source: a template, a script and an API message
    assert {
        "How this study works",
        "Reached the goal!",
        "Are you sure you gave the right answer? Please try again!",
    } <= set(source_messages)
    assert any(path.startswith("static/") for paths in source_messages.values() for path in paths)


@pytest.mark.parametrize("language", TRANSLATED)
def test_every_message_has_a_confirmed_translation(language, source_messages):
    catalogue = _catalogue(language)
    lacking = sorted(text for text in source_messages if (m := catalogue.get(text)) is None or not m.string or m.fuzzy)
    assert not lacking, (
        f"{len(lacking)} message(s) lack a {language} translation; {FIX.format(language=language)}: {lacking}"
    )


@pytest.mark.parametrize("language", TRANSLATED)
def test_the_catalogue_is_up_to_date_with_the_sources(language, source_messages):
    catalogue = _catalogue(language)
    stored = {m.id: {path for path, _line in m.locations} for m in catalogue if m.id}
    stale = sorted(text for text in stored if text not in source_messages)
    moved = sorted(text for text, paths in source_messages.items() if text in stored and stored[text] != paths)
    assert not stale and not moved, (
        f"locales/{language} is stale (messages no longer in the sources: {stale}; used elsewhere now: {moved}); "
        + FIX.format(language=language)
    )


@pytest.mark.parametrize("language", TRANSLATED)
def test_a_translation_keeps_the_parameters_and_the_markup(language):
    for message in _catalogue(language):
        if not message.id or not message.string:
            continue
        assert sorted(PLACEHOLDER.findall(message.string)) == sorted(PLACEHOLDER.findall(message.id)), message.id
        assert sorted(TAG.findall(message.string)) == sorted(TAG.findall(message.id)), message.id
