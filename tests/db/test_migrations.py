import sqlite3

from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine

from app.db.engine import make_engine
from app.db.migrate import alembic_config, upgrade_to_head
from app.db.models import Base


def test_migrations_build_exactly_the_models(tmp_path):
    url = f"sqlite:///{tmp_path / 'm.sqlite3'}"
    upgrade_to_head(url)
    engine = create_engine(url)
    with engine.connect() as connection:
        diff = compare_metadata(MigrationContext.configure(connection, opts={"render_as_batch": True}), Base.metadata)
    engine.dispose()
    assert diff == []


def test_upgrading_keeps_existing_rows_and_fills_new_columns(tmp_path):
    path = tmp_path / "old.sqlite3"
    url = f"sqlite:///{path}"
    command.upgrade(alembic_config(url), "0001")
    with sqlite3.connect(path) as db:
        db.execute(
            "INSERT INTO studies (name, description, answer_check, created_at) VALUES ('s', '', 'retry', '2026-01-01')"
        )
        db.execute(
            "INSERT INTO participant_sessions (study_id, token_hash, label, algorithm, setting, p_btfq, p_rec, p_atfq,"
            " map_art, seed, answer_check, status, completion_code, answers_count, events_count, misses, created_at)"
            " VALUES (1, 'h', '', 'jpal', 'conservative', 0.95, 0.8, 0.8, 'A', 1, 'retry', 'created', 'C', 0, 0, 0,"
            " '2026-01-01')"
        )
    upgrade_to_head(url)
    with sqlite3.connect(path) as db:
        assert db.execute("SELECT algorithms, setting FROM studies").fetchone() == ('["jpal-ha"]', "conservative")
        assert db.execute("SELECT excluded, url_params, algorithm FROM participant_sessions").fetchone() == (
            0,
            "{}",
            "jpal",
        )
        # played before the fast numerics existed: replayed with the exact ones
        assert db.execute("SELECT numerics FROM participant_sessions").fetchone() == ("exact",)


def test_every_sqlite_connection_gets_the_pragmas(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'p.sqlite3'}")
    with engine.connect() as connection:
        read = {
            name: connection.exec_driver_sql(f"PRAGMA {name}").scalar()
            for name in ("journal_mode", "synchronous", "foreign_keys", "busy_timeout")
        }
    engine.dispose()
    assert read == {"journal_mode": "wal", "synchronous": 2, "foreign_keys": 1, "busy_timeout": 10_000}
