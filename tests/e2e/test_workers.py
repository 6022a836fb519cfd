"""`jpal serve --workers 2`: bots play several sessions at once against the two server processes,
each request on a new connection so that consecutive answers of one session land on either
worker, and one participant double-submits every answer over two connections at once. Both
workers answer, every session finishes, and the database holds every acknowledged answer once,
in order."""

from __future__ import annotations

import threading
from collections import Counter
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
from sqlalchemy import Engine, select
from sqlalchemy.orm import Session

from app.core.gridworld import GridMap
from app.core.oracle import SimulatedHuman
from app.db.engine import make_engine, make_session_factory
from app.db.models import ParticipantSession, SessionAnswer, SessionEvent
from app.services.participant import SessionManager, hash_token
from app.services.participant.wire import answer_to_wire, query_from_json
from app.services.simulation.bot import BotResult, play
from tests.e2e.conftest import Server

WORKER = "x-jpal-worker"
ALGORITHMS = ("jpal-ha", "jpal", "parenting", "jpal-ha", "jpal")
DOUBLE_SUBMITTED_ANSWERS = 12


@pytest.fixture
def database(server: Server) -> Iterator[Engine]:
    engine = make_engine(server.database_url)
    yield engine
    engine.dispose()


def new_sessions(engine: Engine, count: int) -> list[str]:
    manager = SessionManager(make_session_factory(engine))
    return [
        manager.create_session(study_name="workers", algorithm=ALGORITHMS[i % len(ALGORITHMS)], seed=900 + i)[0]
        for i in range(count)
    ]


def fresh_connections(server: Server, record: list[tuple[str, str]], token: str) -> httpx.Client:
    """A client that opens a new connection for every request (any worker may accept it) and
    notes which worker answered each answer."""

    def note(response: httpx.Response) -> None:
        if response.request.method == "POST" and response.status_code == 200:
            record.append((token, response.headers[WORKER]))

    return httpx.Client(
        base_url=server.base_url,
        timeout=60.0,
        limits=httpx.Limits(max_keepalive_connections=0),
        event_hooks={"response": [note]},
    )


def double_submit_every_answer(server: Server, token: str, record: list[tuple[str, str]]) -> int:
    """Post each right answer twice at once, over two connections: both replies are 200 and the
    same. Returns the number of answers stored."""
    with fresh_connections(server, record, token) as http, ThreadPoolExecutor(max_workers=2) as pool:
        state = http.get(f"/api/sessions/{token}").json()
        human = SimulatedHuman(GridMap.from_ascii(state["grid"]["art"]))
        for _ in range(DOUBLE_SUBMITTED_ANSWERS):
            query = state["query"]
            preference, warning = answer_to_wire(human.answer(query_from_json(query)))
            body = {"seq": query["seq"], "kind": query["kind"], "preference": preference, "warning": warning}
            body["response_ms"] = 5
            replies = list(pool.map(lambda same: http.post(f"/api/sessions/{token}/answers", json=same), [body, body]))
            assert [reply.status_code for reply in replies] == [200, 200], [reply.text for reply in replies]
            assert replies[0].json() == replies[1].json()
            state = replies[0].json()["state"]
    return DOUBLE_SUBMITTED_ANSWERS


def stored_answers(db: Session, token: str) -> tuple[ParticipantSession, list[int], list[int]]:
    row = db.scalars(select(ParticipantSession).where(ParticipantSession.token_hash == hash_token(token))).one()
    indices = db.scalars(
        select(SessionAnswer.query_index).where(SessionAnswer.session_id == row.id).order_by(SessionAnswer.query_index)
    ).all()
    seqs = db.scalars(
        select(SessionEvent.seq).where(SessionEvent.session_id == row.id).order_by(SessionEvent.seq)
    ).all()
    return row, list(indices), list(seqs)


@pytest.mark.parametrize("server", [2], indirect=True)
def test_two_workers_serve_bots_and_double_submits_and_store_every_answer_once(server: Server, database) -> None:
    tokens = new_sessions(database, len(ALGORITHMS) + 1)
    doubled, played = tokens[0], tokens[1:]
    record: list[tuple[str, str]] = []
    results: dict[str, BotResult] = {}
    errors: list[BaseException] = []

    def bot(index: int, token: str) -> None:
        try:
            with fresh_connections(server, record, token) as http:
                results[token] = play(f"{server.base_url}/s/{token}", mistakes=0.2, seed=index, client=http)
        except BaseException as error:  # BotError carries the status and the server's message
            errors.append(error)

    threads = [threading.Thread(target=bot, args=(i, token)) for i, token in enumerate(played)]
    for thread in threads:
        thread.start()
    doubled_answers = double_submit_every_answer(server, doubled, record)
    for thread in threads:
        thread.join(timeout=300)
    assert not any(thread.is_alive() for thread in threads), "a bot is still playing after 300 s"
    assert errors == [], [str(e) for e in errors]

    workers_of = {token: {worker for t, worker in record if t == token} for token in tokens}
    assert len(Counter(worker for _, worker in record)) == 2  # both workers answered
    assert any(len(workers) == 2 for workers in workers_of.values())  # a session moved between them
    log = (server.data_dir / "server.log").read_text(errors="replace")
    assert "Traceback" not in log and "database is locked" not in log

    with Session(database) as db:
        for token, result in results.items():
            row, indices, seqs = stored_answers(db, token)
            assert result.state["status"] == "finished" and row.status == "finished"
            assert indices == list(range(result.answers)) and row.answers_count == result.answers
            assert row.misses == result.refused
            assert seqs == list(range(row.events_count))
        row, indices, seqs = stored_answers(db, doubled)
        assert indices == list(range(doubled_answers)) and row.misses == 0
        assert seqs == list(range(row.events_count))
