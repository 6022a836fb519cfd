"""Rebuilds start from the session's latest agent snapshot and give exactly the live agent; a
damaged or foreign snapshot is passed over for a full replay; a finished session keeps none."""

import sqlite3

import pytest
import torch
from sqlalchemy import select, update

from app.core.oracle import SimulatedHuman
from app.db import sessions as stored_sessions
from app.db.models import AgentSnapshot, ParticipantSession, SessionAnswer
from app.services.participant import AnswerSubmission, SessionBroken, hash_token
from app.services.participant.creation import SESSION_NUMERICS
from app.services.participant.snapshots import SNAPSHOT_EVERY_EPOCHS
from app.services.participant.transactions import transaction
from app.services.participant.wire import answer_to_wire, query_from_json
from app.services.robot import channel as robot
from tests.scenarios import seed_snapshotted_within


@pytest.fixture(scope="module")
def seed() -> int:
    """A JPAL-HA session that the simulated human keeps running past 50 answers and that reaches
    a snapshot before them, on this machine (29 where the tests were written)."""
    return seed_snapshotted_within("jpal-ha", SESSION_NUMERICS, 50, SNAPSHOT_EVERY_EPOCHS, 29)


def answer_right(manager, token) -> dict:
    query = manager.state(token)["query"]
    preference, warning = answer_to_wire(SimulatedHuman().answer(query_from_json(query)))
    submission = AnswerSubmission(
        seq=query["seq"], kind=query["kind"], preference=preference, warning=warning, response_ms=9
    )
    return manager.submit(token, submission)


def play(manager, token, answers: int | None = None) -> None:
    while manager.state(token)["query"] is not None and (answers is None or answers > 0):
        answer_right(manager, token)
        answers = None if answers is None else answers - 1
    manager._live.snapshots.wait()


def stored_snapshot(manager, session_id) -> AgentSnapshot | None:
    with manager.session_factory() as db:
        return db.scalar(select(AgentSnapshot).where(AgentSnapshot.session_id == session_id))


def agent_tensors(agent) -> list[torch.Tensor]:
    optimizer = agent.policy.optimizer
    tensors = [*agent.policy.network.parameters(), *optimizer.exp_avgs, *optimizer.exp_avg_sqs]
    return [t.detach().clone() for t in tensors]


def damage_answer(manager, session_id, index: int) -> None:
    """Make a stored answer unreplayable: a full replay of the session fails there."""
    with manager.session_factory() as db, db.begin():
        db.execute(
            update(SessionAnswer)
            .where(SessionAnswer.session_id == session_id, SessionAnswer.query_index == index)
            .values(kind="hypothetical")
        )


def test_a_rebuild_restores_the_latest_snapshot_and_replays_only_the_answers_after_it(manager, seed):
    token, session_id = manager.create_session(algorithm="jpal-ha", seed=seed)
    play(manager, token, answers=50)
    snapshot = stored_snapshot(manager, session_id)
    assert snapshot is not None and 0 < snapshot.answers_count <= 50
    live_state, live_tensors = manager.state(token), agent_tensors(manager._live[session_id])
    damage_answer(manager, session_id, 1)  # before the snapshot: only a full replay reads it
    manager.forget_all()  # as a restart would
    assert manager.state(token) == live_state
    for mine, theirs in zip(agent_tensors(manager._live[session_id]), live_tensors, strict=True):
        assert torch.equal(mine, theirs)


def test_the_session_goes_on_after_a_rebuild_from_a_snapshot_as_without_one(manager, seed):
    tokens = [manager.create_session(algorithm="jpal-ha", seed=seed)[0] for _ in range(2)]
    play(manager, tokens[0], answers=50)
    play(manager, tokens[1], answers=50)
    manager.forget_all()  # the first is rebuilt from its snapshot, the second (snapshot emptied) from all answers
    with manager.session_factory() as db, db.begin():
        db.execute(update(AgentSnapshot).where(AgentSnapshot.session_id != _id(manager, tokens[0])).values(data=b""))
    while manager.state(tokens[1])["query"] is not None:
        first, second = answer_right(manager, tokens[0]), answer_right(manager, tokens[1])
        assert first["moves"] == second["moves"]
        assert first["state"] == second["state"] | {"completion_code": first["state"]["completion_code"]}
    assert manager.state(tokens[0])["query"] is None
    assert stored_snapshot(manager, _id(manager, tokens[0])) is None  # finished: no snapshot kept


def _id(manager, token) -> int:
    with manager.session_factory() as db:
        return db.scalar(select(ParticipantSession.id).where(ParticipantSession.token_hash == hash_token(token)))


def test_a_damaged_snapshot_falls_back_to_a_full_replay(manager, seed):
    token, session_id = manager.create_session(algorithm="jpal-ha", seed=seed)
    play(manager, token, answers=50)
    live_state, live_tensors = manager.state(token), agent_tensors(manager._live[session_id])
    data = bytearray(stored_snapshot(manager, session_id).data)
    data[len(data) // 2] ^= 0xFF
    with manager.session_factory() as db, db.begin():
        db.execute(update(AgentSnapshot).where(AgentSnapshot.session_id == session_id).values(data=bytes(data)))
    manager.forget_all()
    assert manager.state(token) == live_state
    for mine, theirs in zip(agent_tensors(manager._live[session_id]), live_tensors, strict=True):
        assert torch.equal(mine, theirs)


def test_a_snapshot_of_another_app_version_is_not_used(manager, seed):
    token, session_id = manager.create_session(algorithm="jpal-ha", seed=seed)
    play(manager, token, answers=50)
    with manager.session_factory() as db, db.begin():
        db.execute(update(AgentSnapshot).where(AgentSnapshot.session_id == session_id).values(app_version="0.0.1"))
    damage_answer(manager, session_id, 1)
    manager.forget_all()
    with pytest.raises(SessionBroken):  # all answers replayed, the damaged one too
        manager.state(token)


@pytest.mark.sqlite_only("holds SQLite's database-wide write lock")
def test_the_robot_state_is_read_while_another_process_holds_the_write_lock(manager, database_url):
    token, _ = manager.create_session(seed=5)
    other = sqlite3.connect(database_url.removeprefix("sqlite:///"), isolation_level=None, timeout=0)
    other.execute("BEGIN IMMEDIATE")
    try:
        state = robot.with_robot(manager.session_factory, hash_token(token), manager.state(token))
        shown = robot.AnswerShown(0)
        with transaction(manager.session_factory, read_only=True) as db:  # as the answer's read
            participant_session = stored_sessions.session_by_token_hash(db, hash_token(token))
            shown(db, participant_session, stored_sessions.study_of(db, participant_session))
        assert shown.state is robot.NO_ROBOT
    finally:
        other.execute("ROLLBACK")
        other.close()
    assert state["robot_status"] == "none"
