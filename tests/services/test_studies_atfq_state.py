"""A study chooses what an after-the-fact query is about; its sessions store, show and replay it."""

import pytest
from sqlalchemy import select

from app.core.algorithms import AtfqState
from app.db.models import ParticipantSession, Study
from app.services.participant import new_agent
from app.services.studies.catalogue import create_study
from app.services.studies.form import StudyForm, StudyValidationError, validate_study

BASE = "http://lab.example"


def sessions_of(factory, study_id: int) -> list[ParticipantSession]:
    with factory() as db:
        query = select(ParticipantSession).where(ParticipantSession.study_id == study_id)
        return list(db.scalars(query.order_by(ParticipantSession.id)))


def test_the_form_defaults_to_recorded_and_refuses_an_unknown_mode():
    design, _ = validate_study(StudyForm(name="a", links="1"))
    assert design.atfq_state == "recorded"
    with pytest.raises(StudyValidationError) as refused:
        validate_study(StudyForm(name="a", links="1", atfq_state="later"))
    assert set(refused.value.errors) == {"atfq_state"}


@pytest.mark.parametrize("mode", ["recorded", "current"])
def test_every_session_of_a_study_runs_and_reports_its_mode(manager, mode):
    factory = manager.session_factory
    design, count = validate_study(
        StudyForm(name=f"s-{mode}", algorithms=["jpal", "jpal-ha"], links="2", atfq_state=mode)
    )
    study_id, links = create_study(factory, design, count, BASE)
    with factory() as db:
        assert db.get(Study, study_id).atfq_state == mode
    rows = sessions_of(factory, study_id)
    assert [row.atfq_state for row in rows] == [mode, mode]
    assert [new_agent(row).config.atfq_state for row in rows] == [AtfqState(mode)] * 2
    token = links[0].url.rsplit("/", 1)[1]
    assert manager.state(token)["atfq_state"] == mode
    assert manager.page_context(token)["atfq_state"] == mode
