"""Races and damaged data in the session service: 4xx with a message, nothing doubled or lost."""

import sqlite3
import threading

import pytest
from sqlalchemy import func, select

from app.core.oracle import SimulatedHuman
from app.db.models import ParticipantSession, SessionAnswer
from app.services.sessions import AnswerSubmission, SessionBroken, SessionClosed
from app.services.wire import answer_to_wire, query_from_json


def right_answer(manager, token) -> AnswerSubmission:
    query = manager.state(token)["query"]
    preference, warning = answer_to_wire(SimulatedHuman().answer(query_from_json(query)))
    return AnswerSubmission(seq=query["seq"], kind=query["kind"], preference=preference, warning=warning, response_ms=9)


def test_a_double_submit_in_flight_gets_the_same_answer_twice_and_stores_it_once(manager):
    token, session_id = manager.create_session(algorithm="jpal-ha", seed=5)
    manager.submit(token, right_answer(manager, token))
    submission = right_answer(manager, token)
    manager.forget_all()  # both requests must rebuild: the slow path, where the race was
    barrier, replies = threading.Barrier(2), []

    def post() -> None:
        barrier.wait()
        replies.append(manager.submit(token, submission))

    threads = [threading.Thread(target=post) for _ in range(2)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert [r["accepted"] for r in replies] == [True, True]
    assert replies[0]["state"]["query"] == replies[1]["state"]["query"]
    with manager.session_factory() as db:
        assert db.scalar(select(func.count()).select_from(SessionAnswer)) == 2
        assert db.get(ParticipantSession, session_id).misses == 0


def test_an_abandoned_session_takes_no_answer(manager):
    token, session_id = manager.create_session(algorithm="jpal", seed=5)
    submission = right_answer(manager, token)
    with manager.session_factory() as db, db.begin():
        db.get(ParticipantSession, session_id).status = "abandoned"
    with pytest.raises(SessionClosed):
        manager.submit(token, submission)


def test_reads_go_on_while_another_process_holds_the_write_lock(manager, database_url):
    token, _ = manager.create_session(seed=5)
    other = sqlite3.connect(database_url.removeprefix("sqlite:///"), isolation_level=None)
    other.execute("BEGIN IMMEDIATE")
    try:
        assert manager.state(token)["query"]["kind"] == "episode_gate"
    finally:
        other.execute("ROLLBACK")
        other.close()


def test_a_damaged_answer_log_fails_the_session_with_a_message(manager):
    token, session_id = manager.create_session(algorithm="jpal-ha", seed=5)
    manager.submit(token, right_answer(manager, token))
    manager.submit(token, right_answer(manager, token))
    with manager.session_factory() as db, db.begin():
        row = db.scalars(select(SessionAnswer).where(SessionAnswer.query_index == 1)).one()
        row.kind = "hypothetical"  # no longer fits the question that was asked
    manager.forget_all()
    with pytest.raises(SessionBroken, match="marked failed"):
        manager.state(token)
    with manager.session_factory() as db:
        assert db.get(ParticipantSession, session_id).status == "failed"
