"""Each step of handling an answer fails once: the request fails cleanly (a 5xx JSON telling the
client to retry), the repeated answer then works, nothing is stored twice and the session's agent
ends exactly as it would have without the failure."""

from __future__ import annotations

import functools
import sqlite3
from collections.abc import Callable, Iterator
from typing import Any

import pytest
import torch
from fastapi.testclient import TestClient
from sqlalchemy import event, func, select
from sqlalchemy.exc import OperationalError

from app.config import Settings
from app.core.agent import Agent
from app.core.oracle import SimulatedHuman
from app.core.policy import PolicyLearner
from app.core.randomness import TrialRandomness
from app.db import sessions as stored_sessions
from app.db.models import ParticipantSession, SessionAnswer
from app.services.participant import SessionManager, config_of, grid_of, numerics_of
from app.services.participant import state as state_json
from app.services.participant.wire import answer_to_wire, query_from_json
from app.services.simulation.bot import play
from app.web.app import create_app
from tests.databases import ON_POSTGRES


class InjectedFault(RuntimeError):
    pass


class Once:
    """Wraps ``original``: once armed, its next call raises; every later call goes through."""

    def __init__(self, original: Callable[..., Any], error: Exception | None = None) -> None:
        self.original = original
        self.error = error or InjectedFault("injected")
        self.armed = False
        self.fired = False

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        if self.armed and not self.fired:
            self.fired = True
            raise self.error
        return self.original(*args, **kwargs)

    def __get__(self, instance: object, owner: type | None = None) -> Callable[..., Any]:
        """As a method (patched onto a class), it binds like the function it replaces."""
        return self if instance is None else functools.partial(self, instance)


def _add_answer(monkeypatch: pytest.MonkeyPatch, _manager: SessionManager) -> Once:
    fault = Once(stored_sessions.add_answer)
    monkeypatch.setattr(stored_sessions, "add_answer", fault)
    return fault


def _commit(_monkeypatch: pytest.MonkeyPatch, manager: SessionManager, error: Exception | None = None) -> Once:
    """The commit of the transaction that stores an answer fails (after its rows were flushed)."""
    fault = Once(lambda: None, error)

    def flushed(db: Any, _context: Any) -> None:
        if any(isinstance(row, SessionAnswer) for row in db.new):
            db.info["answer_flushed"] = True

    def before_commit(db: Any) -> None:
        if db.info.pop("answer_flushed", False):
            fault()

    event.listen(manager.session_factory, "after_flush", flushed)
    event.listen(manager.session_factory, "before_commit", before_commit)
    return fault


def _commit_busy(monkeypatch: pytest.MonkeyPatch, manager: SessionManager) -> Once:
    """The database gives up at COMMIT: SQLite waited too long for its lock ("database is locked"),
    PostgreSQL found the transaction in a deadlock."""
    if ON_POSTGRES:
        import psycopg

        busy: Exception = psycopg.errors.DeadlockDetected("deadlock detected")
    else:
        busy = sqlite3.OperationalError("database is locked")
    return _commit(monkeypatch, manager, OperationalError("COMMIT", {}, busy))


def _agent_answer(monkeypatch: pytest.MonkeyPatch, _manager: SessionManager) -> Once:
    fault = Once(Agent.answer)
    monkeypatch.setattr(Agent, "answer", fault)
    return fault


def _training(monkeypatch: pytest.MonkeyPatch, _manager: SessionManager) -> Once:
    """Training fails half-way through the agent's step: the agent in memory is now damaged."""
    fault = Once(PolicyLearner.train)
    monkeypatch.setattr(PolicyLearner, "train", fault)
    return fault


def _append_events(monkeypatch: pytest.MonkeyPatch, _manager: SessionManager) -> Once:
    fault = Once(stored_sessions.append_events)
    monkeypatch.setattr(stored_sessions, "append_events", fault)
    return fault


def _session_state(monkeypatch: pytest.MonkeyPatch, _manager: SessionManager) -> Once:
    """Building the response fails after the answer was committed."""
    fault = Once(state_json.session_state)
    monkeypatch.setattr(state_json, "session_state", fault)
    return fault


RETRY = (500, {"detail": "internal error; please retry"})
BUSY = (503, {"detail": "the database is busy; please retry in a moment"})
FAULTS = {  # the step: (its fault, whether the answer is stored before it fails, the response)
    "storing the answer": (_add_answer, False, RETRY),
    "committing": (_commit, False, RETRY),
    "committing, database busy": (_commit_busy, False, BUSY),
    "the agent's answer": (_agent_answer, False, RETRY),
    "training": (_training, False, RETRY),
    "storing the events": (_append_events, False, RETRY),
    "building the response": (_session_state, True, RETRY),
}


@pytest.fixture
def tolerant_client(manager: SessionManager, tmp_path: Any) -> Iterator[TestClient]:
    settings = Settings(data_dir=tmp_path, base_url="http://testserver")
    with TestClient(create_app(settings, manager), raise_server_exceptions=False) as test_client:
        yield test_client


def right_answer(state: dict[str, Any]) -> dict[str, Any]:
    query = state["query"]
    preference, warning = answer_to_wire(SimulatedHuman().answer(query_from_json(query)))
    return {"seq": query["seq"], "kind": query["kind"], "preference": preference, "warning": warning, "response_ms": 7}


def stored_answers(manager: SessionManager, session_id: int) -> list[int]:
    with manager.session_factory() as db:
        return list(
            db.scalars(
                select(SessionAnswer.query_index)
                .where(SessionAnswer.session_id == session_id)
                .order_by(SessionAnswer.query_index)
            )
        )


def crash_free_agent(manager: SessionManager, session_id: int) -> Agent:
    with manager.session_factory() as db:
        participant_session = db.get(ParticipantSession, session_id)
        assert participant_session is not None
    agent = Agent(
        config_of(participant_session),
        TrialRandomness.for_trial(participant_session.seed, 0),
        grid_of(participant_session),
        speedups=numerics_of(participant_session),  # the session's own numerics, as its replay uses
    )
    human = SimulatedHuman(agent.grid)
    while agent.pending is not None:
        agent.answer(human.answer(agent.pending))
    return agent


@pytest.mark.parametrize("step", list(FAULTS))
def test_a_step_failing_once_fails_the_request_cleanly_and_the_retry_works(step, manager, tolerant_client, monkeypatch):
    install, stored_before_failing, (status, detail) = FAULTS[step]
    token, session_id = manager.create_session(algorithm="jpal-ha", seed=7)
    api = f"/api/sessions/{token}"
    fault = install(monkeypatch, manager)
    state = tolerant_client.get(api).json()
    for _ in range(5):  # mid-session: the live agent has state to lose
        state = tolerant_client.post(f"{api}/answers", json=right_answer(state)).json()["state"]
    fault.armed = True  # from now on: the next call fails, later ones go through (the fault is gone)
    while True:  # answer rightly until the faulty step runs (training, e.g., not on every answer)
        body = right_answer(state)
        response = tolerant_client.post(f"{api}/answers", json=body)
        if fault.fired:
            break
        assert response.status_code == 200, response.text
        state = response.json()["state"]
    assert (response.status_code, response.json()) == (status, detail)
    seq = body["seq"]
    assert stored_before_failing or session_id not in manager._live  # the agent was ahead of the database
    assert stored_answers(manager, session_id) == list(range(seq + 1 if stored_before_failing else seq))
    assert tolerant_client.get(api).json()["query"]["seq"] == (seq + 1 if stored_before_failing else seq)

    retried = tolerant_client.post(f"{api}/answers", json=body)
    assert retried.status_code == 200 and retried.json()["accepted"]
    assert retried.json()["state"]["query"]["seq"] == seq + 1
    assert stored_answers(manager, session_id) == list(range(seq + 1))

    finished = play(f"http://testserver/s/{token}", client=tolerant_client)
    assert finished.state["status"] == "finished"
    assert stored_answers(manager, session_id) == list(range(seq + 1 + finished.answers))
    live, reference = manager._live[session_id], crash_free_agent(manager, session_id)
    assert live.counters.as_dict() == reference.counters.as_dict()
    assert live.answers_received == reference.answers_received and live.optimal_found
    for mine, theirs in zip(live.policy.network.parameters(), reference.policy.network.parameters(), strict=True):
        assert torch.equal(mine, theirs)
    with manager.session_factory() as db:
        assert db.scalar(select(func.count()).select_from(SessionAnswer)) == seq + 1 + finished.answers
