"""Two server processes on one database, as `jpal serve --workers 2` runs them: two SessionManager
instances, each with its own engine and cache, serving the same session. Whatever the
interleaving, every answer is stored once, in order, and both give the same replies.

The interleavings two processes can produce are made certain by holding one manager at a point
of its write with SQLAlchemy engine events (before its write transaction begins, or inside it
before it stores the answer) until the other has done its part. Runs on whatever database the
``database_url`` fixture gives (SQLite, or PostgreSQL when the suite is pointed at one)."""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from sqlalchemy import Engine, event, select

from app.core.oracle import SimulatedHuman
from app.db.engine import READ_ONLY, make_engine, make_session_factory
from app.db.models import ParticipantSession, SessionAnswer
from app.services.participant import AnswerSubmission, QueryOutOfOrder, SessionManager
from app.services.participant.wire import answer_to_wire, query_from_json
from app.web.api_errors import status_of

WAIT_SECONDS = 60  # only a safety net: a broken interleaving fails instead of hanging


@pytest.fixture
def workers(database_url) -> Iterator[tuple[SessionManager, SessionManager, Engine, Engine]]:
    engines = [make_engine(database_url), make_engine(database_url)]
    first, second = (SessionManager(make_session_factory(engine)) for engine in engines)
    yield first, second, engines[0], engines[1]
    for engine in engines:
        engine.dispose()


def right_answer(manager: SessionManager, token: str) -> AnswerSubmission:
    query = manager.state(token)["query"]
    preference, warning = answer_to_wire(SimulatedHuman().answer(query_from_json(query)))
    return AnswerSubmission(seq=query["seq"], kind=query["kind"], preference=preference, warning=warning, response_ms=9)


def wrong_answer(submission: AnswerSubmission) -> AnswerSubmission:
    assert submission.kind == "justified_pair"
    return AnswerSubmission(
        seq=submission.seq, kind=submission.kind, preference=submission.preference, warning=not submission.warning
    )


def answer_until_a_move_question(manager: SessionManager, token: str, at_least: int) -> AnswerSubmission:
    """Answer rightly until ``at_least`` answers are stored and a move question is pending."""
    submission = right_answer(manager, token)
    while submission.seq < at_least or submission.kind != "justified_pair":
        manager.submit(token, submission)
        submission = right_answer(manager, token)
    return submission


def stored(manager: SessionManager, session_id: int) -> tuple[list[int], ParticipantSession]:
    with manager.session_factory() as db:
        indices = db.scalars(
            select(SessionAnswer.query_index)
            .where(SessionAnswer.session_id == session_id)
            .order_by(SessionAnswer.query_index)
        ).all()
        return list(indices), db.get(ParticipantSession, session_id)


def listen_first(engine: Engine, name: str, listener: Callable[..., None]) -> None:
    """Add ``listener`` before the engine's own listeners (``insert=True`` does not order engine
    events): re-register those after it."""
    own = list(getattr(engine.dispatch, name))
    for fn in own:
        event.remove(engine, name, fn)
    event.listen(engine, name, listener)
    for fn in own:
        event.listen(engine, name, fn)


class Hold:
    """Stops the first write of one engine's manager (once armed) at ``where`` until released.

    ``begin``: before its write transaction begins, so no lock is held yet (it has read and
    trained on what was stored before). A table name: inside the transaction, after the locked
    read of the session row, just before the first row is inserted into that table."""

    def __init__(self, engine: Engine, where: str) -> None:
        self.reached = threading.Event()
        self.release = threading.Event()
        self.armed = False
        self.insert = f"INSERT INTO {where.upper()} "
        if where == "begin":
            listen_first(engine, "begin", self._on_begin)  # before the engine's own BEGIN IMMEDIATE
        else:
            event.listen(engine, "before_cursor_execute", self._on_statement)

    def _on_begin(self, connection: Any) -> None:
        if not connection.get_execution_options().get(READ_ONLY):
            self._hold()

    def _on_statement(self, _conn: Any, _cursor: Any, statement: str, *_args: Any) -> None:
        if statement.lstrip().upper().startswith(self.insert):
            self._hold()

    def _hold(self) -> None:
        if not self.armed:
            return
        self.armed = False
        self.reached.set()
        assert self.release.wait(WAIT_SECONDS), "the test never released the held write"


def signal_on_write(engine: Engine) -> threading.Event:
    """An event set when this engine's manager is about to begin a write transaction."""
    reached = threading.Event()

    def on_begin(connection: Any) -> None:
        if not connection.get_execution_options().get(READ_ONLY):
            reached.set()

    listen_first(engine, "begin", on_begin)
    return reached


def in_thread(call: Callable[[], Any]) -> tuple[threading.Thread, dict[str, Any]]:
    outcome: dict[str, Any] = {}

    def run() -> None:
        try:
            outcome["reply"] = call()
        except Exception as error:
            outcome["error"] = error

    thread = threading.Thread(target=run)
    thread.start()
    return thread, outcome


def joined(thread: threading.Thread, outcome: dict[str, Any]) -> dict[str, Any]:
    thread.join(WAIT_SECONDS)
    assert not thread.is_alive()
    return outcome


def test_a_cached_agent_is_brought_up_to_date_with_answers_stored_by_the_other_worker(workers):
    first, second, _, _ = workers
    token, session_id = first.create_session(algorithm="jpal-ha", seed=11)
    first.submit(token, right_answer(first, token))  # the first worker caches the agent after one answer
    for _ in range(3):
        second.submit(token, right_answer(second, token))
    assert first.state(token) == second.state(token)  # not the first worker's stale agent
    assert first.state(token)["query"]["seq"] == 4
    reply = first.submit(token, right_answer(first, token))
    assert reply["accepted"] and reply["state"] == second.state(token)
    fresh = SessionManager(first.session_factory)  # a third process, replaying from scratch
    assert fresh.state(token) == first.state(token)
    assert stored(first, session_id)[0] == [0, 1, 2, 3, 4]


def test_a_stale_worker_gets_a_409_for_a_different_answer_to_a_question_the_other_answered(workers):
    first, second, _, _ = workers
    token, session_id = first.create_session(algorithm="jpal", seed=3, answer_check="accept")
    submission = answer_until_a_move_question(first, token, 1)
    second.submit(token, submission)
    with pytest.raises(QueryOutOfOrder, match="already answered differently"):
        first.submit(token, wrong_answer(submission))
    indices, row = stored(first, session_id)
    assert indices == list(range(submission.seq + 1)) and row.answers_count == submission.seq + 1


@pytest.mark.parametrize("where", ["begin", "session_answers"])
def test_the_same_answer_on_two_workers_at_once_is_stored_once_and_both_get_the_same_reply(workers, where):
    first, second, first_engine, second_engine = workers
    token, session_id = first.create_session(algorithm="jpal-ha", seed=5)
    submission = answer_until_a_move_question(first, token, 2)
    second.state(token)  # both workers have the session cached
    hold = Hold(first_engine, where)
    hold.armed = True
    second_writes = signal_on_write(second_engine)
    held, first_outcome = in_thread(lambda: first.submit(token, submission))
    assert hold.reached.wait(WAIT_SECONDS)
    if where == "begin":
        # The first worker has read and trained but not begun writing: the second one commits first.
        second_reply = second.submit(token, submission)
        hold.release.set()
        first_reply = joined(held, first_outcome)["reply"]
    else:
        # The first worker holds the session's lock: the second one queues behind it on the database.
        waiting, second_outcome = in_thread(lambda: second.submit(token, submission))
        assert second_writes.wait(WAIT_SECONDS)
        hold.release.set()
        first_reply = joined(held, first_outcome)["reply"]
        second_reply = joined(waiting, second_outcome)["reply"]
    assert first_reply["accepted"] and first_reply == second_reply
    indices, row = stored(first, session_id)
    assert indices == list(range(submission.seq + 1))
    assert row.answers_count == submission.seq + 1 and row.misses == 0
    assert first.state(token) == second.state(token) == SessionManager(first.session_factory).state(token)


def race_a_wrong_answer_against_the_right_one(workers, answer_check: str):
    """The first worker, held as it begins its write, submits a wrong answer while the second
    stores the right one; returns (token, session id, the right submission, the first's outcome)."""
    first, second, first_engine, _ = workers
    token, session_id = first.create_session(algorithm="jpal", seed=8, answer_check=answer_check)
    submission = answer_until_a_move_question(first, token, 1)
    hold = Hold(first_engine, "begin")
    hold.armed = True
    held, first_outcome = in_thread(lambda: first.submit(token, wrong_answer(submission)))
    assert hold.reached.wait(WAIT_SECONDS)
    assert second.submit(token, submission)["accepted"]
    hold.release.set()
    return token, session_id, submission, joined(held, first_outcome)


def test_different_answers_on_two_workers_at_once_store_the_first_and_refuse_the_other_with_409(workers):
    first, second, _, _ = workers
    token, session_id, submission, outcome = race_a_wrong_answer_against_the_right_one(workers, "accept")
    error = outcome["error"]
    assert isinstance(error, QueryOutOfOrder) and status_of(error) == 409
    with first.session_factory() as db:
        answer = db.scalars(
            select(SessionAnswer).where(
                SessionAnswer.session_id == session_id, SessionAnswer.query_index == submission.seq
            )
        ).one()
    assert (answer.preference, answer.warning) == (submission.preference, submission.warning)
    assert first.state(token) == second.state(token)


def test_a_refused_answer_racing_an_accepted_one_on_the_other_worker_is_a_409_and_no_miss(workers):
    first = workers[0]
    # retry: a wrong answer is refused (and would count a miss)
    _, session_id, submission, outcome = race_a_wrong_answer_against_the_right_one(workers, "retry")
    assert isinstance(outcome["error"], QueryOutOfOrder)
    indices, row = stored(first, session_id)
    assert indices == list(range(submission.seq + 1)) and row.misses == 0


def test_two_workers_answering_one_session_at_the_same_moment_agree_on_every_reply(workers):
    first, second, _, _ = workers
    token, session_id = first.create_session(algorithm="jpal-ha", seed=21)
    barrier = threading.Barrier(2)
    replies: list[list[dict[str, Any]]] = [[], []]
    errors: list[BaseException] = []

    def play(index: int, manager: SessionManager) -> None:
        try:
            for _ in range(8):  # each round: both workers get the same answer at once
                submission = right_answer(manager, token)
                barrier.wait(WAIT_SECONDS)
                replies[index].append(manager.submit(token, submission))
        except BaseException as error:
            errors.append(error)
            barrier.abort()

    threads = [threading.Thread(target=play, args=(i, m)) for i, m in enumerate((first, second))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(WAIT_SECONDS * 4)
    assert errors == []
    assert replies[0] == replies[1] and all(reply["accepted"] for reply in replies[0])
    indices, row = stored(first, session_id)
    assert indices == list(range(8)) and row.answers_count == 8 and row.misses == 0


def test_two_refusals_at_the_same_moment_on_two_workers_both_count_as_misses(workers):
    first, second, first_engine, second_engine = workers
    token, session_id = first.create_session(algorithm="jpal", seed=8)
    submission = answer_until_a_move_question(first, token, 1)
    second.state(token)
    hold = Hold(first_engine, "session_events")  # inside the refusal's transaction, row locked
    hold.armed = True
    second_writes = signal_on_write(second_engine)
    held, first_outcome = in_thread(lambda: first.submit(token, wrong_answer(submission)))
    assert hold.reached.wait(WAIT_SECONDS)
    waiting, second_outcome = in_thread(lambda: second.submit(token, wrong_answer(submission)))
    assert second_writes.wait(WAIT_SECONDS)
    hold.release.set()
    replies = [joined(held, first_outcome)["reply"], joined(waiting, second_outcome)["reply"]]
    assert [reply["accepted"] for reply in replies] == [False, False]
    indices, row = stored(first, session_id)
    assert row.misses == 2 and indices == list(range(submission.seq))
    assert first.state(token)["misses"] == 2
