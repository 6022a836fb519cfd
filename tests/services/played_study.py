"""A study of bot-played sessions, made once per test module (playing is the slow part)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from fastapi.testclient import TestClient
from sqlalchemy.orm import Session, sessionmaker

from app.config import Settings
from app.db.engine import make_engine, make_session_factory
from app.db.migrate import upgrade_to_head
from app.services.participant import SessionManager
from app.services.simulation.bot import play


@dataclass
class PlayedStudy:
    manager: SessionManager
    client: TestClient
    path: Path
    factory: sessionmaker[Session]

    def play(self, algorithm: str, seed: int, mistakes: float, **options: object) -> int:
        """Create a session in study "demo" and let the bot play it, its answers unmarked as a
        person's would be (``simulated=True``: marked as `jpal bot` marks them); its id."""
        answer_check = options.pop("answer_check", None)
        options.setdefault("simulated", False)  # the bot stands in for a person's answers here
        token, session_id = self.manager.create_session(algorithm=algorithm, seed=seed, answer_check=answer_check)
        play(f"http://testserver/s/{token}", client=self.client, mistakes=mistakes, seed=seed, **options)  # type: ignore[arg-type]
        return session_id


@contextmanager
def played_study(tmp_path: Path, fresh_database) -> Iterator[PlayedStudy]:
    with fresh_database(tmp_path / "study.sqlite3") as url:
        upgrade_to_head(url)
        engine = make_engine(url)
        factory = make_session_factory(engine)
        manager = SessionManager(factory)
        settings = Settings(data_dir=tmp_path, base_url="http://testserver")
        from app.web.app import create_app

        with TestClient(create_app(settings, manager)) as client:
            yield PlayedStudy(manager, client, tmp_path, factory)
        engine.dispose()
