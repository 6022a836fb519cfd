"""Migration 0005 on a database with data: accounts keep what they could do (admin),
studies keep their sessions and answers (SQLite must not copy and drop the studies table: its
sessions would go with it), and the new columns are filled."""

from __future__ import annotations

import sqlalchemy as sa
from alembic import command
from sqlalchemy import create_engine, text

from app.db.migrate import alembic_config, upgrade_to_head


def test_upgrading_to_0005_keeps_studies_sessions_and_accounts(data_dir_database):
    command.upgrade(alembic_config(data_dir_database), "0004")
    engine = create_engine(data_dir_database)
    with engine.begin() as db:
        db.execute(
            text(
                "INSERT INTO studies (name, description, answer_check, created_at)"
                " VALUES ('s', '', 'retry', '2026-01-01')"
            )
        )
        db.execute(
            text(
                "INSERT INTO participant_sessions (study_id, token_hash, label, algorithm, setting, p_btfq, p_rec,"
                " p_atfq, map_art, seed, answer_check, status, completion_code, answers_count, events_count, misses,"
                " created_at) VALUES ((SELECT id FROM studies), 'h', '', 'jpal', 'conservative', 0.95, 0.8, 0.8, 'A',"
                " 1, 'retry', 'running', 'C', 1, 0, 0, '2026-01-01')"
            )
        )
        db.execute(
            text(
                "INSERT INTO session_answers (session_id, query_index, kind, response_ms, agreed, received_at)"
                " VALUES ((SELECT id FROM participant_sessions), 0, 'episode_gate', 5, TRUE, '2026-01-01')"
            )
        )
        db.execute(
            text("INSERT INTO experimenters (username, password_hash, created_at) VALUES ('old', 'x', '2026-01-01')")
        )
    upgrade_to_head(data_dir_database)
    with engine.connect() as db:
        assert db.execute(text("SELECT max_refusals_per_question, owner_id FROM studies")).one() == (20, None)
        assert db.execute(text("SELECT count(*) FROM participant_sessions")).scalar() == 1
        assert db.execute(text("SELECT count(*) FROM session_answers")).scalar() == 1
        assert db.execute(text("SELECT role, disabled_at FROM experimenters")).one() == ("admin", None)
        tables = set(sa.inspect(db).get_table_names())
    assert {"dashboard_sessions", "study_shares"} <= tables
    with engine.begin() as db:  # new accounts default to experimenter
        db.execute(
            text("INSERT INTO experimenters (username, password_hash, created_at) VALUES ('new', 'x', '2026-01-02')")
        )
        assert db.execute(text("SELECT role FROM experimenters WHERE username = 'new'")).scalar() == "experimenter"
    engine.dispose()
