"""A real `jpal serve` killed with SIGKILL at random moments, 50 times (JPAL_CRASH_KILLS), while
bots answer.

Nothing acknowledged may be lost or doubled, every session still finishes, and each session's
agent is exactly the one the same seed and answers give without any crash.
"""

from __future__ import annotations

import itertools
import os
import random
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import torch
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.core.agent import Agent
from app.core.gridworld import GridMap
from app.core.oracle import SimulatedHuman
from app.core.randomness import TrialRandomness
from app.db.engine import make_engine, make_session_factory
from app.db.models import ParticipantSession, SessionAnswer, SessionEvent
from app.services.participant import SessionManager, config_of, grid_of, hash_token, numerics_of, rebuild
from app.services.participant.wire import answer_to_wire, query_from_json, query_kind
from tests.e2e.conftest import Server, start_server

# The PostgreSQL pass (make unit-postgres) kills 25 times, to keep CI within its time budget.
KILLS = int(os.environ.get("JPAL_CRASH_KILLS", "50"))
# A bound on the kill phase, so that a server that stops coming back cannot hang the run (the test
# fails if it ends with fewer kills). 50 kills took ~4 min on 2 busy cores of the faster machine, 400 s
# alone on the slower one and more than 480 s there beside the PostgreSQL pass (40 kills by then).
KILL_PHASE_S = 1200.0
DELAY_S = (0.05, 0.6)  # uniformly random: from the restarted server's health (or first answer) to its SIGKILL
# The first request after a restart takes ~1.5 s (lazy imports, then the replay), so a kill soon
# after health mostly lands in a replay. This share of kills waits for the first acknowledged
# answer (at most PROGRESS_WAIT_S) before its random delay, to land amid answers being stored.
AMID_ANSWERS_SHARE = 1 / 3
PROGRESS_WAIT_S = 6.0
ALGORITHMS = ("jpal-ha", "jpal", "parenting")
DRIVER_DEADLINE_S = 600.0

Content = tuple[str, str | None, bool | None]  # kind, preference, warning
Ack = tuple[str, int, str, str | None, bool | None]  # token, seq, kind, preference, warning


class Unexpected(AssertionError):
    """The server answered with something a crash cannot explain (a 4xx, or a 5xx other than 503)."""


@dataclass
class Driver:
    """A bot that survives its server dying: re-reads the state after any lost request."""

    base_url: str
    next_token: Callable[[], str | None]
    acks: list[Ack]
    finals: dict[str, dict[str, Any]]
    tokens: list[str] = field(default_factory=list)
    error: BaseException | None = None

    def run(self) -> None:
        with httpx.Client(base_url=self.base_url, timeout=30.0) as http:
            try:
                while (token := self.next_token()) is not None:
                    self.tokens.append(token)
                    self.finals[token] = self._play(http, token)
            except BaseException as error:  # reported by the test thread
                self.error = error

    def _play(self, http: httpx.Client, token: str) -> dict[str, Any]:
        state = self._request(http, "GET", token)
        assert state is not None
        human = SimulatedHuman(GridMap.from_ascii(state["grid"]["art"]))
        while state["query"] is not None:
            body = state["query"]
            preference, warning = answer_to_wire(human.answer(query_from_json(body)))
            answer = {"seq": body["seq"], "kind": body["kind"], "preference": preference, "warning": warning}
            reply = self._request(http, "POST", token, {**answer, "response_ms": 1})
            if reply is None:  # lost: it may or may not have been stored, the state tells
                state = self._request(http, "GET", token)
                assert state is not None
                continue
            assert reply["accepted"], reply
            self.acks.append((token, body["seq"], body["kind"], preference, warning))
            state = reply["state"]
        return state

    def _request(
        self, http: httpx.Client, method: str, token: str, body: dict[str, Any] | None = None
    ) -> dict[str, Any] | None:
        """The JSON of a 200; for a POST None if the server died or was busy (GETs retry)."""
        path = f"/api/sessions/{token}" + ("/answers" if method == "POST" else "")
        deadline = time.monotonic() + DRIVER_DEADLINE_S
        while time.monotonic() < deadline:
            try:
                response = http.request(method, path, json=body)
            except httpx.TransportError:
                time.sleep(0.05)
                if method == "POST":
                    return None
                continue
            if response.status_code == 200:
                reply: dict[str, Any] = response.json()
                return reply
            if response.status_code != 503:
                raise Unexpected(f"{method} {path}: {response.status_code} {response.text[:300]}")
            time.sleep(0.05)
            if method == "POST":
                return None
        raise TimeoutError(f"{method} {path}: no answer within {DRIVER_DEADLINE_S} s")


class SessionSupply:
    """The first sessions come from `jpal link`; later ones (while killing goes on) are created
    directly in the database, as `jpal link` does, to keep the bots busy."""

    def __init__(self, server: Server, count: int) -> None:
        self._links = [
            server.jpal("link", "--algorithm", ALGORITHMS[i % 3], "--seed", str(100 + i), "--study", "crash")
            .strip()
            .rsplit("/", 1)[-1]
            for i in range(count)
        ]
        self._engine = make_engine(server.database_url)
        self._manager = SessionManager(make_session_factory(self._engine))
        self._numbers = itertools.count(count)
        self._lock = threading.Lock()
        self.closed = threading.Event()

    def next_token(self) -> str | None:
        with self._lock:
            if self._links:
                return self._links.pop(0)
            if self.closed.is_set():
                return None
            i = next(self._numbers)
        token, _ = self._manager.create_session(
            study_name="crash", algorithm=ALGORITHMS[i % 3], seed=100 + i, label=f"crash-{i}"
        )
        return token

    def dispose(self) -> None:
        self._engine.dispose()


@dataclass
class KillLog:
    kills: int = 0
    restart_s: list[float] = field(default_factory=list)
    progress_wait_s: list[float] = field(default_factory=list)
    acks_per_life: list[int] = field(default_factory=list)

    def __str__(self) -> str:
        return (
            f"{self.kills} kills; mean restart {mean(self.restart_s):.2f} s, mean wait for an answer "
            f"{mean(self.progress_wait_s):.2f} s ({len(self.progress_wait_s)} times), "
            f"{sum(self.acks_per_life)} answers acknowledged in between, "
            f"{sum(n > 0 for n in self.acks_per_life)} kills after an answer"
        )


def mean(values: list[float]) -> float:
    return sum(values) / max(1, len(values))


def _wait_for_progress(acks: list[Ack], since: int, drivers: list[threading.Thread]) -> float:
    """Until the restarted server acknowledges an answer, or PROGRESS_WAIT_S (replays can be slow)."""
    started = time.monotonic()
    while len(acks) <= since and time.monotonic() - started < PROGRESS_WAIT_S:
        assert any(t.is_alive() for t in drivers), "every bot stopped while the server was being killed"
        time.sleep(0.01)
    return time.monotonic() - started


def _kill_repeatedly(server: Server, acks: list[Ack], drivers: list[threading.Thread]) -> tuple[Server, KillLog]:
    rng = random.Random(20261214)
    port = int(server.base_url.rsplit(":", 1)[1])
    started, log = time.monotonic(), KillLog()
    while log.kills < KILLS and time.monotonic() - started < KILL_PHASE_S:
        before = len(acks)
        if rng.random() < AMID_ANSWERS_SHARE:
            log.progress_wait_s.append(_wait_for_progress(acks, before, drivers))
        time.sleep(rng.uniform(*DELAY_S))
        server.process.send_signal(signal.SIGKILL)
        server.process.wait(timeout=10)
        log.kills += 1
        log.acks_per_life.append(len(acks) - before)
        restarting = time.monotonic()
        server = start_server(server.data_dir, server.database_url, port=port)
        log.restart_s.append(time.monotonic() - restarting)
    return server, log


def _without_crashes(participant_session: ParticipantSession) -> tuple[Agent, list[Content]]:
    """The session's agent played to its end by the simulated human in this process, and its answers."""
    agent = Agent(
        config_of(participant_session),
        TrialRandomness.for_trial(participant_session.seed, 0),
        grid_of(participant_session),
        speedups=numerics_of(participant_session),  # the session's own numerics, as its replay uses
    )
    human, answers = SimulatedHuman(agent.grid), list[Content]()
    while agent.pending is not None:
        answer = human.answer(agent.pending)
        answers.append((query_kind(agent.pending), *answer_to_wire(answer)))
        agent.answer(answer)
    return agent, answers


def _summary(agent: Agent) -> dict[str, Any]:
    return {
        **agent.counters.as_dict(),
        "optimal_found": agent.optimal_found,
        "memory_size": len(agent.memory),
        "answers_received": agent.answers_received,
        "training_calls": agent.policy.training_calls,
        "epochs_run": agent.policy.epochs_run,
    }


def _check_session(db: Session, token: str, acks: list[Ack], final: dict[str, Any]) -> None:
    participant_session = db.scalars(
        select(ParticipantSession).where(ParticipantSession.token_hash == hash_token(token))
    ).one()
    rows = list(
        db.scalars(
            select(SessionAnswer)
            .where(SessionAnswer.session_id == participant_session.id)
            .order_by(SessionAnswer.query_index)
        )
    )
    assert [row.query_index for row in rows] == list(range(len(rows)))
    assert participant_session.status == "finished" and participant_session.answers_count == len(rows)
    stored = {row.query_index: (row.kind, row.preference, row.warning) for row in rows}
    for _, seq, *content in (ack for ack in acks if ack[0] == token):
        assert stored[seq] == tuple(content), f"acknowledged answer {seq} of {token} differs in the database"
    events = list(
        db.scalars(
            select(SessionEvent).where(SessionEvent.session_id == participant_session.id).order_by(SessionEvent.seq)
        )
    )
    assert [e.query_index for e in events if e.event_type == "answer"] == list(range(len(rows)))
    assert [e.seq for e in events] == list(range(len(events)))
    assert sum(e.event_type == "finished" for e in events) == 1

    reference, answers = _without_crashes(participant_session)
    assert [stored[i] for i in range(len(rows))] == answers
    replayed = rebuild(participant_session, rows)
    assert _summary(replayed) == _summary(reference)
    for (name, mine), theirs in zip(
        replayed.policy.network.state_dict().items(), reference.policy.network.state_dict().values(), strict=True
    ):
        assert torch.equal(mine, theirs), f"parameter {name} of {token} differs from the crash-free agent"
    assert final["counters"] == {
        **reference.counters.as_dict(),
        "optimal_found": reference.optimal_found,
        "memory_size": len(reference.memory),
    }


def test_repeated_sigkills_lose_and_double_nothing(tmp_path: Path, data_dir_database: str) -> None:
    server = start_server(tmp_path, data_dir_database)
    supply = SessionSupply(server, count=len(ALGORITHMS))
    acks: list[Ack] = []
    finals: dict[str, dict[str, Any]] = {}
    drivers = [Driver(server.base_url, supply.next_token, acks, finals) for _ in ALGORITHMS]
    threads = [threading.Thread(target=d.run, daemon=True) for d in drivers]
    try:
        for thread in threads:
            thread.start()
        server, kill_log = _kill_repeatedly(server, acks, threads)
        supply.closed.set()  # the bots finish the sessions they are playing, then stop
        for thread in threads:
            thread.join(timeout=120)
    finally:
        supply.closed.set()
        server.process.terminate()
        server.process.wait(timeout=10)
        supply.dispose()
    for driver in drivers:
        assert driver.error is None, repr(driver.error)
    assert not any(t.is_alive() for t in threads), "a bot did not finish its session after the kills"
    tokens = [token for driver in drivers for token in driver.tokens]
    assert len(set(tokens)) == len(tokens) and len(acks) == len(set(acks))
    assert "Traceback" not in (tmp_path / "server.log").read_text(errors="replace")
    engine = make_engine(server.database_url)
    try:
        with Session(engine) as db:
            for token in tokens:
                _check_session(db, token, acks, finals[token])
    finally:
        engine.dispose()
    assert kill_log.kills == KILLS, f"only {kill_log} in {KILL_PHASE_S} s"
    assert sum(n > 0 for n in kill_log.acks_per_life) >= KILLS // 5, f"too few kills amid answers: {kill_log}"
    print(f"{kill_log}; {len(tokens)} sessions")
