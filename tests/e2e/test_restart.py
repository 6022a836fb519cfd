"""A server killed with SIGKILL mid-session resumes at the same pending question, nothing lost."""

from __future__ import annotations

import signal

import httpx
from sqlalchemy import create_engine, select

from app.db.models import ParticipantSession, SessionAnswer
from app.services.participant import hash_token
from app.services.simulation.bot import play
from tests.e2e.conftest import start_server


def test_kill_9_and_restart_resumes_the_session(tmp_path, data_dir_database):
    server = start_server(tmp_path, data_dir_database)
    try:
        url = server.jpal("link", "--algorithm", "jpal-ha", "--seed", "77").strip()
        token = url.rsplit("/", 1)[-1]
        partial = play(url, max_answers=30)
        before = httpx.get(f"{server.base_url}/api/sessions/{token}", timeout=60).json()
        assert partial.answers == 30 and before["query"]["seq"] == 30
        server.process.send_signal(signal.SIGKILL)
        server.process.wait(timeout=10)
        port = int(server.base_url.rsplit(":", 1)[1])
        server = start_server(tmp_path, data_dir_database, port=port)
        after = httpx.get(f"{server.base_url}/api/sessions/{token}", timeout=60).json()
        assert after["query"] == before["query"]
        assert (after["total_steps"], after["questions_answered"]) == (
            before["total_steps"],
            before["questions_answered"],
        )
        finished = play(url)
        assert finished.state["status"] == "finished" and finished.state["optimal_found"]
    finally:
        server.process.terminate()
        server.process.wait(timeout=10)
    engine = create_engine(server.database_url)
    with engine.connect() as db:
        session = db.execute(select(ParticipantSession).where(ParticipantSession.token_hash == hash_token(token))).one()
        indices = db.scalars(select(SessionAnswer.query_index).where(SessionAnswer.session_id == session.id)).all()
    engine.dispose()
    assert sorted(indices) == list(range(30 + finished.answers))
