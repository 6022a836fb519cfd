"""Eight bots answer eight sessions at once, without think time, against a real `jpal serve` on
SQLite: no bot sees an error (no 5xx, no "database is locked") and nothing is lost or doubled."""

from __future__ import annotations

import threading
import time

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.engine import make_engine, make_session_factory
from app.db.models import ParticipantSession, SessionAnswer
from app.services.participant import SessionManager, hash_token
from app.services.simulation.bot import BotResult, play
from tests.e2e.conftest import Server

BOTS = 8
ALGORITHMS = ("jpal-ha", "jpal", "parenting")


def _links(server: Server) -> list[str]:
    """Eight new sessions, made as `jpal link` makes them (in this process: eight CLI runs take long)."""
    engine = make_engine(server.database_url)
    try:
        manager = SessionManager(make_session_factory(engine))
        tokens = [
            manager.create_session(study_name="crowd", algorithm=ALGORITHMS[i % 3], seed=500 + i)[0]
            for i in range(BOTS)
        ]
    finally:
        engine.dispose()
    return [f"{server.base_url}/s/{token}" for token in tokens]


def test_eight_bots_at_once_see_no_error(server: Server) -> None:
    urls = _links(server)
    results: dict[str, BotResult] = {}
    errors: list[BaseException] = []
    barrier = threading.Barrier(BOTS)

    def bot(index: int) -> None:
        barrier.wait()
        try:
            results[urls[index]] = play(urls[index], mistakes=0.2, seed=index)
        except BaseException as error:  # BotError carries the status and the server's message
            errors.append(error)

    started = time.monotonic()
    threads = [threading.Thread(target=bot, args=(i,)) for i in range(BOTS)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=90)
    assert not any(t.is_alive() for t in threads), "a bot is still playing after 90 s"
    assert errors == [], [str(e) for e in errors]
    assert time.monotonic() - started < 90
    log = (server.data_dir / "server.log").read_text(errors="replace")
    assert "database is locked" not in log and "Traceback" not in log

    engine = make_engine(server.database_url)
    try:
        with Session(engine) as db:
            for url, result in results.items():
                assert result.state["status"] == "finished" and result.state["completion_code"]
                row = db.scalars(
                    select(ParticipantSession).where(
                        ParticipantSession.token_hash == hash_token(url.rsplit("/", 1)[-1])
                    )
                ).one()
                indices = db.scalars(
                    select(SessionAnswer.query_index)
                    .where(SessionAnswer.session_id == row.id)
                    .order_by(SessionAnswer.query_index)
                ).all()
                assert list(indices) == list(range(result.answers)) and row.answers_count == result.answers
                assert row.status == "finished" and row.misses == result.refused
    finally:
        engine.dispose()
    assert len(results) == BOTS
