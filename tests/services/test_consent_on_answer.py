"""The session manager itself refuses an answer before consent (docs/study-protocol.md), in the
transaction that reads the session for the answer; the web layer only maps it to 409."""

import pytest

from app.services.participant import AnswerSubmission
from app.services.participant.errors import ConsentRequired
from app.services.participant.protocol import steps
from tests.protocol_study import protocol_links

GATE = AnswerSubmission(seq=0, kind="episode_gate", response_ms=5)


def test_an_answer_before_consent_is_refused_and_the_same_answer_after_it_is_taken(manager):
    token = protocol_links(manager)[0]  # every page on, consent included
    with pytest.raises(ConsentRequired, match="the consent page comes first"):
        manager.submit(token, GATE)
    refused = manager.state(token)
    assert refused["status"] == "created" and refused["query"]["seq"] == 0  # nothing stored: still pending
    steps.give_consent(manager.session_factory, token, "agreed")
    taken = manager.submit(token, GATE)
    assert taken["accepted"] is True and taken["state"]["query"]["seq"] == 1


def test_a_study_without_a_consent_page_takes_answers_at_once(manager):
    token = protocol_links(manager, protocol={})[0]  # the default protocol: no consent text
    assert manager.submit(token, GATE)["accepted"] is True


def test_a_participant_who_declined_gives_no_answer(manager):
    token = protocol_links(manager)[0]
    steps.give_consent(manager.session_factory, token, "declined")
    with pytest.raises(ConsentRequired):
        manager.submit(token, GATE)
