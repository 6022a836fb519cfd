"""The protocol on the dashboard: the study form's protocol field (errors name the field and the
item) and the questionnaire's summary on the study's analysis page."""

import html
import json

from app.services.participant.protocol.spec import EXAMPLE_PROTOCOL, TLX_IDS
from app.services.simulation.bot import play
from app.services.studies import catalogue as studies
from tests.web.test_dashboard import _cheap_password_hashes, csrf, links_of, new_study, token_of  # noqa: F401

BAD = {"questionnaire": [{"type": "nasa_tlx"}, {"type": "likert", "id": "fun", "text": "Fun?", "points": 4}]}


def test_a_bad_protocol_gives_the_form_again_naming_the_item(client, csrf):  # noqa: F811
    response = new_study(client, csrf, name="bad protocol", protocol=json.dumps(BAD))
    text = html.unescape(response.text)
    assert response.status_code == 422 and "questionnaire item 2 ('fun'): points is 5 or 7" in text
    assert "low is a text of 1 to 100 characters" in text and '"points": 4' in text  # the field is kept
    assert "bad protocol" not in client.get("/dashboard").text


def test_a_study_with_the_example_protocol_asks_consent_and_summarises_its_questionnaire(client, csrf, manager):  # noqa: F811
    created = new_study(client, csrf, name="with protocol", protocol=json.dumps(EXAMPLE_PROTOCOL), links="1")
    assert created.status_code == 201
    token = token_of(links_of(created.text)[0])
    assert 'id="view-consent"' in client.get(f"/s/{token}").text
    play(f"http://testserver/s/{token}", client=client, seed=4)  # agrees, then trains
    answers = {**{item: 20 + 10 * i for i, item in enumerate(TLX_IDS)}, "understood": 5, "device": 0}
    assert client.post(f"/api/sessions/{token}/questionnaire", json={"answers": answers}).status_code == 200
    (study,) = [s.study for s in studies.list_studies(manager.session_factory) if s.study.name == "with protocol"]
    page = client.get(f"/dashboard/studies/{study.id}/analysis").text
    assert 'id="questionnaire-summary"' in page and "tlx_mental" in page and "understood" in page
    assert "45.0 ± 0.0" in page  # the raw TLX: the mean of 20, 30, ..., 70
    assert "Time to complete training" in page


def test_a_deeply_nested_protocol_is_a_422_naming_the_field(client, csrf):  # noqa: F811
    nested = '{"a":' * 1200 + "1" + "}" * 1200
    response = new_study(client, csrf, name="nested protocol", protocol=nested)
    text = html.unescape(response.text)
    assert response.status_code == 422 and "16 levels deep" in text
    assert "nested protocol" not in client.get("/dashboard").text


def test_brackets_inside_strings_do_not_count_as_nesting():
    from app.services.participant.protocol.spec import nesting_depth

    assert nesting_depth('{"consent_text": "[[[[{{{{\\"]]"}') == 1
    assert nesting_depth('[[{"a": [1]}]]') == 4
