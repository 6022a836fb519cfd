"""Migration 0008_language: the studies stored before it keep their rows and are in English."""

import sqlalchemy as sa
from alembic import command
from sqlalchemy import create_engine, text
from sqlalchemy.orm import Session

from app.db.engine import make_engine
from app.db.migrate import alembic_config, upgrade_to_head
from app.db.models import Study


def test_studies_stored_before_the_language_keep_their_rows_and_show_english(data_dir_database):
    command.upgrade(alembic_config(data_dir_database), "0007")
    engine = create_engine(data_dir_database)
    with engine.begin() as db:
        for name in ("first", "second"):
            db.execute(
                text(
                    "INSERT INTO studies (name, description, answer_check, algorithms, setting, atfq_state,"
                    " created_at) VALUES (:name, 'read this', 'accept', '[\"jpal\"]', 'relaxed', 'current',"
                    " '2026-01-01')"
                ),
                {"name": name},
            )
    upgrade_to_head(data_dir_database)
    with Session(make_engine(data_dir_database)) as db:
        stored = db.execute(sa.select(Study).order_by(Study.name)).scalars().all()
        assert [(s.name, s.description, s.answer_check, s.atfq_state) for s in stored] == [
            ("first", "read this", "accept", "current"),
            ("second", "read this", "accept", "current"),
        ]
        assert [s.language for s in stored] == ["en", "en"]
    command.downgrade(alembic_config(data_dir_database), "0007")
    assert "language" not in {column["name"] for column in sa.inspect(engine).get_columns("studies")}
    with engine.connect() as db:
        assert db.execute(text("SELECT count(*) FROM studies")).scalar_one() == 2
    engine.dispose()
