"""A study's language: chosen on the dashboard (or by `jpal link`), shown on its participant page."""

import re

import pytest

from app.languages import SOURCE_LANGUAGE, catalogue, language_name, shipped_languages
from app.web.messages import english, page_messages
from tests.web.test_dashboard import (  # noqa: F401 (fixtures)
    _cheap_password_hashes,
    csrf,
    links_of,
    new_study,
    study_id_of,
    token_of,
)

UI_MESSAGES = re.compile(r'<script type="application/json" id="ui-messages">(.*?)</script>', re.S)


def test_shipped_languages_are_english_first_and_named_in_both_languages():
    assert shipped_languages()[0] == SOURCE_LANGUAGE and "de" in shipped_languages()
    assert language_name("de") == "German (Deutsch)" and language_name("en") == "English"


def test_the_german_translator_translates_and_escapes_parameters():
    _ = page_messages("de")["_"]
    assert _("Thank you!") == catalogue("de").translations["Thank you!"] != "Thank you!"
    # a template message is markup; a parameter is text, escaped
    assert "<strong>" in _("<strong>Road</strong> (light, plain): safe ground.")
    assert _("Not in any catalogue, %(who)s", who="<b>") == "Not in any catalogue, &lt;b&gt;"
    assert english("Hello %(name)s", name="a & b") == "Hello a &amp; b"


def test_the_scripts_get_their_messages_and_not_the_templates():
    scripts = page_messages("de")["ui_messages"]
    assert scripts["Reached the goal!"] == catalogue("de").translations["Reached the goal!"]
    assert "North" in scripts and "How this study works" not in scripts
    assert page_messages("en")["ui_messages"] == {}


def test_a_language_without_a_catalogue_gives_english_pages():
    with pytest.raises(ValueError, match="no catalogue for language 'xx'"):
        catalogue("xx")
    fallback = page_messages("xx")  # e.g. a study whose catalogue was removed: English, not a 500
    assert fallback["language"] == SOURCE_LANGUAGE and fallback["_"]("Thank you!") == "Thank you!"


def test_a_german_study_shows_its_participants_german(client, csrf):  # noqa: F811
    response = new_study(client, csrf, name="berlin", language="de", links="1")
    assert response.status_code == 201
    page = client.get(f"/s/{token_of(links_of(response.text)[0])}").text
    assert '<html lang="de">' in page
    german = catalogue("de").translations
    assert german["How this study works"] in page and "How this study works" not in page
    assert german["Reached the goal!"] in UI_MESSAGES.search(page).group(1)
    study_page = client.get(f"/dashboard/studies/{study_id_of(response.text)}").text
    assert "German (Deutsch)" in study_page
    assert '<html lang="en">' in study_page  # the dashboard stays English


def test_a_study_is_english_unless_told_otherwise(client, csrf):  # noqa: F811
    response = new_study(client, csrf, name="london", links="1")
    page = client.get(f"/s/{token_of(links_of(response.text)[0])}").text
    assert '<html lang="en">' in page and "How this study works" in page
    assert 'ui-messages">{}</script>' in page


def test_the_form_offers_the_shipped_languages_and_refuses_others(client, csrf):  # noqa: F811
    form = client.get("/dashboard/studies/new").text
    assert re.findall(
        r'<option value="(\w+)"[^>]*>[^<]*</option>', form.split('id="language"')[1].split("</select>")[0]
    ) == list(shipped_languages())
    response = new_study(client, csrf, name="atlantis", language="xx")
    assert response.status_code == 422
    assert f"the language is one of {', '.join(shipped_languages())}" in response.text


def test_a_session_made_for_an_existing_study_keeps_its_language(manager):
    from app.services.participant.errors import InvalidLanguage

    token, _ = manager.create_session(study_name="wien", language="de")
    assert manager.page_context(token)["language"] == "de"
    again, _ = manager.create_session(study_name="wien")  # no language named: the study's
    assert manager.page_context(again)["language"] == "de"
    with pytest.raises(InvalidLanguage, match="study 'wien' is in language 'de', not 'en'"):
        manager.create_session(study_name="wien", language="en")
    english_token, _ = manager.create_session(study_name="leeds")
    assert manager.page_context(english_token)["language"] == SOURCE_LANGUAGE


@pytest.mark.subprocess
def test_jpal_link_makes_a_study_in_a_language_and_refuses_another_for_it(tmp_path, fresh_database):
    from tests.databases import fresh_data_dir

    with fresh_data_dir(tmp_path) as data_dir:
        assert data_dir.jpal("link", "--study", "zürich", "--language", "de").returncode == 0
        refused = data_dir.jpal("link", "--study", "zürich", "--language", "en")
        assert refused.returncode != 0
        assert refused.stderr.splitlines() == [
            "jpal: error: Invalid value for --language: study 'zürich' is in language 'de', not 'en'"
        ]
