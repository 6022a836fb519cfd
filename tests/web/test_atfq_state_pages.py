"""The dashboard's study form chooses the ATFQ mode; the participant page explains that mode."""

from tests.web.test_dashboard import (  # noqa: F401 (fixtures)
    _cheap_password_hashes,
    csrf,
    links_of,
    new_study,
    study_id_of,
    token_of,
)


def test_a_current_mode_study_tells_its_participants_what_a_saved_question_means(client, csrf):  # noqa: F811
    response = new_study(client, csrf, name="published", atfq_state="current", links="1")
    assert response.status_code == 201
    token = token_of(links_of(response.text)[0])
    page = " ".join(client.get(f"/s/{token}").text.split())  # the template wraps its lines
    assert "Saved questions" in page and "for that current position" in page
    assert "Questions about earlier moments" not in page
    assert client.get(f"/api/sessions/{token}").json()["atfq_state"] == "current"
    study_page = client.get(f"/dashboard/studies/{study_id_of(response.text)}").text
    assert "about the agent's position when asked" in study_page


def test_the_default_study_keeps_the_earlier_moments_instructions(client, csrf):  # noqa: F811
    response = new_study(client, csrf, name="paper", links="1")
    token = token_of(links_of(response.text)[0])
    page = client.get(f"/s/{token}").text
    assert "Questions about earlier moments" in page and "Saved questions" not in page
    assert client.get(f"/api/sessions/{token}").json()["atfq_state"] == "recorded"


def test_an_unknown_mode_gives_the_form_again_with_the_reason(client, csrf):  # noqa: F811
    response = new_study(client, csrf, name="odd", atfq_state="tomorrow")
    assert response.status_code == 422 and "an after-the-fact query is about one of recorded, current" in response.text
