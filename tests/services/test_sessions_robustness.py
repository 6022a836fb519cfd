"""Races and damaged data in the session service: 4xx with a message, nothing doubled or lost."""

import dataclasses
import sqlite3
import threading
import time
from collections.abc import Callable

import pytest
from sqlalchemy import Engine, create_engine, func, select, text

from app.core.oracle import SimulatedHuman
from app.db.models import ParticipantSession, SessionAnswer, SessionEvent, Study
from app.services.participant import AnswerSubmission, SessionBroken, SessionClosed
from app.services.participant.wire import answer_to_wire, query_from_json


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


@pytest.mark.sqlite_only("holds SQLite's database-wide write lock")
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


postgres_only = pytest.mark.postgres("row locks of concurrent writers")


class RowLockedElsewhere:
    """Another connection (another server process, say) that holds a session's row locked, in an
    open transaction, until it commits."""

    def __init__(self, database_url: str, session_id: int) -> None:
        self.engine = create_engine(database_url)
        self.connection = self.engine.connect()
        self.session_id = session_id
        self.connection.execute(
            text("SELECT id FROM participant_sessions WHERE id = :id FOR UPDATE"), {"id": session_id}
        )

    def waiters(self) -> int:
        return self.count_waiters(self.engine)

    @staticmethod
    def count_waiters(engine: Engine) -> int:
        """How many connections wait for a lock right now."""
        with engine.connect() as observer:
            return int(observer.execute(text("SELECT count(*) FROM pg_locks WHERE NOT granted")).scalar_one())

    def commit(self) -> None:
        self.connection.commit()
        self.connection.close()
        self.engine.dispose()


def in_thread(work: Callable[[], object]) -> tuple[threading.Thread, list[object]]:
    """Run ``work`` in a thread; the list gets what it returned or raised."""
    outcome: list[object] = []

    def run() -> None:
        try:
            outcome.append(work())
        except Exception as error:
            outcome.append(error)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread, outcome


def wait_until(condition: Callable[[], bool], what: str) -> None:
    deadline = time.monotonic() + 60  # a guard against a hang, not a measurement
    while not condition():
        assert time.monotonic() < deadline, f"gave up waiting until {what}"
        time.sleep(0.02)


@postgres_only
def test_reads_go_on_while_another_transaction_holds_the_session_row(manager, database_url):
    token, session_id = manager.create_session(seed=5)
    other = RowLockedElsewhere(database_url, session_id)
    try:
        thread, outcome = in_thread(lambda: manager.state(token))
        thread.join(timeout=60)
        assert not thread.is_alive(), "a read waited for a writer's row lock"
        assert outcome[0]["query"]["kind"] == "episode_gate"
    finally:
        other.commit()


@postgres_only
def test_an_answer_racing_an_abandon_from_another_process_is_refused_not_stored(manager, database_url):
    token, session_id = manager.create_session(algorithm="jpal", seed=5)
    submission = right_answer(manager, token)
    other = RowLockedElsewhere(database_url, session_id)
    try:
        thread, outcome = in_thread(lambda: manager.submit(token, submission))
        wait_until(lambda: other.waiters() > 0, "the answer waits for the row")
        other.connection.execute(
            text("UPDATE participant_sessions SET status = 'abandoned' WHERE id = :id"), {"id": session_id}
        )
    finally:
        other.commit()
    thread.join(timeout=60)
    assert isinstance(outcome[0], SessionClosed), outcome
    with manager.session_factory() as db:
        stored = db.get(ParticipantSession, session_id)
        assert (stored.status, stored.answers_count) == ("abandoned", 0)
        assert db.scalar(select(func.count()).select_from(SessionAnswer)) == 0


@postgres_only
def test_two_processes_refusing_answers_at_once_count_both_misses_and_number_the_log_once(manager, database_url):
    from app.db.engine import make_engine, make_session_factory
    from app.services.participant import SessionManager

    token, session_id = manager.create_session(algorithm="jpal", seed=5)
    manager.submit(token, right_answer(manager, token))  # the episode gate; next, a pair with a warning
    right = right_answer(manager, token)
    wrong = dataclasses.replace(right, warning=not right.warning)
    second_engine = make_engine(database_url)  # another server process: its own cache and locks
    second = SessionManager(make_session_factory(second_engine))
    second.state(token)
    other = RowLockedElsewhere(database_url, session_id)
    try:
        threads = [in_thread(lambda m=m: m.submit(token, wrong)) for m in (manager, second)]
        wait_until(lambda: other.waiters() >= 2, "both answers wait for the row")
    finally:
        other.commit()
    for thread, _ in threads:
        thread.join(timeout=60)
    second_engine.dispose()
    outcomes = [outcome[0] for _, outcome in threads]
    assert all(isinstance(o, dict) and o["accepted"] is False for o in outcomes), outcomes
    with manager.session_factory() as db:
        stored = db.get(ParticipantSession, session_id)
        seqs = db.scalars(select(SessionEvent.seq).where(SessionEvent.session_id == session_id)).all()
        assert (stored.misses, stored.events_count) == (2, len(seqs))
        assert sorted(seqs) == list(range(len(seqs)))


@postgres_only
def test_a_study_created_by_another_process_meanwhile_is_used_not_duplicated(manager, database_url):
    engine = create_engine(database_url)
    other = engine.connect()  # another process creates the study; its insert is not committed yet
    other.execute(
        text(
            "INSERT INTO studies (name, description, answer_check, algorithms, setting, created_at)"
            " VALUES ('race', '', 'accept', '[\"jpal\"]', 'conservative', now())"
        )
    )
    try:
        thread, outcome = in_thread(lambda: manager.create_session(study_name="race", algorithm="jpal", seed=5))
        wait_until(lambda: RowLockedElsewhere.count_waiters(engine) > 0, "the second insert waits for the first")
        other.commit()
    finally:
        other.close()
    thread.join(timeout=60)
    engine.dispose()
    assert isinstance(outcome[0], tuple), outcome
    with manager.session_factory() as db:
        studies = db.scalars(select(Study).where(Study.name == "race")).all()
        session = db.get(ParticipantSession, outcome[0][1])
        assert len(studies) == 1 and session.study_id == studies[0].id
        assert session.answer_check == "accept"  # the other process's study, as it made it
