"""The preferences JSONL matches the stored answers one for one, with mu as the agent stored it."""

import json
from collections.abc import Iterator

import pytest
from sqlalchemy import select

from app.core.agent_questions import HARD_TARGETS, SOFT_TARGETS
from app.db.models import SessionAnswer
from app.services.data import preferences
from app.services.data.export import iso_utc
from app.services.participant.wire import PAIR_CHOICES, THREE_WAY_CHOICES
from tests.services.played_study import PlayedStudy, played_study


@pytest.fixture(scope="module")
def study(tmp_path_factory, fresh_database) -> Iterator[PlayedStudy]:
    with played_study(tmp_path_factory.mktemp("preferences"), fresh_database) as played:
        played.play("jpal-ha", seed=3, mistakes=0.2)
        played.play("parenting", seed=4, mistakes=0.0, max_answers=20)
        yield played


@pytest.fixture(scope="module")
def records(study) -> list[dict]:
    path = study.path / "preferences.jsonl"
    count = preferences.write_preferences_file(study.manager.session_factory, path)
    lines = path.read_text(encoding="utf-8").splitlines()
    assert count == len(lines)
    return [json.loads(line) for line in lines]


def test_one_record_per_stored_preference_answer(study, records):
    with study.manager.session_factory() as db:
        stored = db.scalars(
            select(SessionAnswer)
            .where(SessionAnswer.kind.in_(preferences.PREFERENCE_KINDS))
            .order_by(SessionAnswer.session_id, SessionAnswer.query_index)
        ).all()
    assert len(stored) == len(records) > 0
    for row, record in zip(stored, records, strict=True):
        assert (record["session_id"], record["query_index"], record["kind"]) == (
            row.session_id,
            row.query_index,
            row.kind,
        )
        assert (record["preference"], record["warning"], record["agreed"]) == (row.preference, row.warning, row.agreed)
        assert record["received_at"] == iso_utc(row.received_at) and record["response_ms"] == row.response_ms


def test_records_describe_the_state_and_the_moves(records):
    for record in records:
        row, col = record["state"]["position"]
        assert record["state"]["board"][row][col] == "A"
        if record["kind"] == "hypothetical":
            assert record["action"] in range(4) and record["first"] is None and record["origin"]
        else:
            assert {record["first"], record["second"]} <= set(range(4)) and record["first"] != record["second"]


def test_mu_is_the_target_the_answer_sets(records):
    """Where an answer creates or sets the asked pair's entry, mu is the spec's target for that
    answer (soft or hard, docs/algorithm.md §3.3), oriented as the question was asked."""
    targets = set(SOFT_TARGETS.values()) | set(HARD_TARGETS.values())
    checked = 0
    for record in records:
        assert all(0.0 <= entry["mu"] <= 1.0 for entry in record["memory"])
        if record["mu"] is None:
            continue
        assert record["mu"] in targets
        choices = PAIR_CHOICES if record["kind"] == "pair" else THREE_WAY_CHOICES
        preference = choices[record["preference"]]
        if record["mu"] in (HARD_TARGETS[preference], SOFT_TARGETS.get(preference)):
            checked += 1
    assert checked == sum(r["mu"] is not None for r in records) > 0
