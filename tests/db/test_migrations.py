import subprocess
import sys
from pathlib import Path

import pytest
import sqlalchemy as sa
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import create_engine, text
from sqlalchemy.orm import Session

from app.core.algorithms import AtfqState
from app.core.gridworld import DEFAULT_MAP
from app.db.engine import make_engine
from app.db.migrate import alembic_config, newest_revision, upgrade_to_head
from app.db.models import Base, ParticipantSession, SimulationRun
from app.services.participant import new_agent
from app.services.simulation.runs import plan_of

STUDIES = sa.table("studies", sa.column("algorithms", sa.JSON), sa.column("setting", sa.String))
PROJECT_ROOT = Path(__file__).resolve().parents[2]
SESSIONS = sa.table(
    "participant_sessions",
    sa.column("excluded", sa.Boolean),
    sa.column("url_params", sa.JSON),
    sa.column("algorithm", sa.String),
    sa.column("numerics", sa.String),
)


# The rows the upgrade tests store before upgrading, with the columns an older revision had
# (0001: the first schema; 0004: algorithms and setting on studies, numerics, exclusion and URL
# parameters on sessions). A test overrides what it checks and adds what its revision has besides.
STUDY_0001 = {"name": "s", "description": "", "answer_check": "retry", "created_at": "2026-01-01"}
STUDY_0004 = {**STUDY_0001, "algorithms": '["jpal"]', "setting": "conservative"}
SESSION_0001 = {
    "token_hash": "h",
    "label": "",
    "algorithm": "jpal",
    "setting": "conservative",
    "p_btfq": 0.95,
    "p_rec": 0.8,
    "p_atfq": 0.8,
    "map_art": "A",
    "seed": 1,
    "answer_check": "retry",
    "status": "created",
    "completion_code": "C",
    "answers_count": 0,
    "events_count": 0,
    "misses": 0,
    "created_at": "2026-01-01",
}
SESSION_0004 = {**SESSION_0001, "numerics": "fast", "excluded": False, "url_params": "{}"}
KEPT_STUDY = {**STUDY_0004, "description": "kept"}  # the tests look for this description after upgrading
RUNNING_SESSION = {**SESSION_0004, "status": "running", "answers_count": 3, "events_count": 9}


def insert_row(db, table: str, row: dict[str, object]) -> None:
    """One row of ``table`` with these columns, by plain SQL (the models describe the newest schema)."""
    columns, values = ", ".join(row), ", ".join(f":{column}" for column in row)
    db.execute(text(f"INSERT INTO {table} ({columns}) VALUES ({values})"), row)


def insert_study(db, row: dict[str, object]) -> int:
    insert_row(db, "studies", row)
    return db.execute(text("SELECT id FROM studies WHERE name = :name"), {"name": row["name"]}).scalar_one()


def insert_study_and_session(db, study: dict[str, object], session: dict[str, object]) -> None:
    insert_row(db, "participant_sessions", {"study_id": insert_study(db, study), **session})


def test_migrations_build_exactly_the_models(data_dir_database):
    upgrade_to_head(data_dir_database)
    engine = create_engine(data_dir_database)
    with engine.connect() as connection:
        diff = compare_metadata(MigrationContext.configure(connection, opts={"render_as_batch": True}), Base.metadata)
    engine.dispose()
    assert diff == []


def test_downgrading_to_nothing_and_upgrading_again_works(data_dir_database):
    upgrade_to_head(data_dir_database)
    command.downgrade(alembic_config(data_dir_database), "base")
    engine = create_engine(data_dir_database)
    assert sa.inspect(engine).get_table_names() == ["alembic_version"]
    upgrade_to_head(data_dir_database)
    assert set(sa.inspect(engine).get_table_names()) == {"alembic_version", *Base.metadata.tables}
    engine.dispose()


def test_upgrading_keeps_existing_rows_and_fills_new_columns(data_dir_database):
    command.upgrade(alembic_config(data_dir_database), "0001")
    engine = create_engine(data_dir_database)
    with engine.begin() as db:
        insert_study_and_session(db, STUDY_0001, SESSION_0001)
    upgrade_to_head(data_dir_database)
    with engine.connect() as db:
        assert db.execute(sa.select(STUDIES)).one() == (["jpal-ha"], "conservative")
        # played before the fast numerics existed (migration 0004): replayed with the exact ones
        assert db.execute(sa.select(SESSIONS)).one() == (False, {}, "jpal", "exact")
    engine.dispose()


def test_rows_stored_before_atfq_state_keep_recorded_and_replay_with_it(data_dir_database):
    command.upgrade(alembic_config(data_dir_database), "0004")
    engine = create_engine(data_dir_database)
    with engine.begin() as db:
        relaxed = {"setting": "relaxed", "p_btfq": 0.8, "p_rec": 0.5, "p_atfq": 0.5}
        session = {**SESSION_0004, **relaxed, "map_art": "\n".join(DEFAULT_MAP.art)}
        insert_study_and_session(db, {**STUDY_0004, "setting": "relaxed"}, session)
        db.execute(
            text(
                "INSERT INTO simulation_runs (label, algorithm, setting, p_btfq, p_rec, p_atfq, trials, seed,"
                " numerics, source, status, trials_done, created_at) VALUES ('r', 'jpal-ha', 'relaxed', 0.8, 0.5,"
                " 0.5, 3, 7, 'fast', 'cli', 'finished', 3, '2026-01-01')"
            )
        )
    upgrade_to_head(data_dir_database)
    with engine.connect() as db:
        for table in ("studies", "participant_sessions", "simulation_runs"):
            assert db.execute(text(f"SELECT atfq_state FROM {table}")).scalars().all() == ["recorded"]
    with Session(make_engine(data_dir_database)) as db:
        stored = db.execute(sa.select(ParticipantSession)).scalar_one()
        assert new_agent(stored).config.atfq_state is AtfqState.RECORDED
        run = db.execute(sa.select(SimulationRun)).scalar_one()
        assert plan_of(run).agent.atfq_state is AtfqState.RECORDED
    engine.dispose()


@pytest.mark.sqlite_only("reads SQLite's PRAGMAs")
def test_every_sqlite_connection_gets_the_pragmas(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'p.sqlite3'}")
    with engine.connect() as connection:
        read = {
            name: connection.exec_driver_sql(f"PRAGMA {name}").scalar()
            for name in ("journal_mode", "synchronous", "foreign_keys", "busy_timeout")
        }
    engine.dispose()
    assert read == {"journal_mode": "wal", "synchronous": 2, "foreign_keys": 1, "busy_timeout": 10_000}


@pytest.mark.postgres("its connection settings")
def test_every_postgresql_connection_talks_utc_and_a_dropped_one_is_replaced(database_url):
    engine = make_engine(database_url)
    with engine.connect() as connection:
        settings = connection.execute(
            text("SELECT current_setting('TimeZone'), current_setting('application_name'), pg_backend_pid()")
        ).one()
    assert settings[:2] == ("UTC", "jpal")
    killer = create_engine(database_url)
    with killer.connect() as other:  # as a server restart would: the pooled connection is gone
        assert other.execute(text("SELECT pg_terminate_backend(:pid)"), {"pid": settings[2]}).scalar() is True
    killer.dispose()
    with engine.connect() as connection:  # the pre-ping notices and reconnects
        assert connection.execute(text("SELECT pg_backend_pid()")).scalar() != settings[2]
    engine.dispose()


@pytest.mark.subprocess
def test_migrators_started_together_on_a_new_database_all_succeed(data_dir_database):
    # As several `jpal` processes starting at once would (alembic alone: the same env.py, no torch).
    command = [
        sys.executable,
        "-m",
        "alembic",
        "-c",
        str(PROJECT_ROOT / "migrations" / "alembic.ini"),
        "-x",
        f"url={data_dir_database}",
    ]
    processes = [
        subprocess.Popen([*command, "upgrade", "head"], cwd=PROJECT_ROOT, stderr=subprocess.PIPE, text=True)
        for _ in range(4)
    ]
    errors = [process.communicate(timeout=120)[1] for process in processes]
    assert [process.returncode for process in processes] == [0] * len(processes), errors
    engine = create_engine(data_dir_database)
    with engine.connect() as db:
        head = ScriptDirectory.from_config(alembic_config(data_dir_database)).get_current_head()
        assert db.execute(text("SELECT version_num FROM alembic_version")).scalars().all() == [head]
    assert set(sa.inspect(engine).get_table_names()) == {"alembic_version", *Base.metadata.tables}
    engine.dispose()


def test_the_robot_migration_keeps_studies_and_sessions_and_takes_acks(data_dir_database):
    command.upgrade(alembic_config(data_dir_database), "0004")
    engine = create_engine(data_dir_database)
    with engine.begin() as db:
        insert_study_and_session(db, KEPT_STUDY, RUNNING_SESSION)
    upgrade_to_head(data_dir_database)
    robot_options = sa.table(
        "studies",
        sa.column("description"),
        sa.column("robot_wait"),
        sa.column("robot_timeout_s"),
        sa.column("robot_shows_position"),
    )
    with engine.begin() as db:
        # existing studies do not wait for a robot and draw the position as before
        assert db.execute(sa.select(robot_options)).one() == ("kept", False, 30, False)
        assert db.execute(text("SELECT answers_count, events_count FROM participant_sessions")).one() == (3, 9)
        session_id = db.execute(text("SELECT id FROM participant_sessions")).scalar()
        db.execute(
            text("INSERT INTO robot_links (session_id, key_hash, connected, created_at) VALUES (:s, 'k', false, :t)"),
            {"s": session_id, "t": "2026-01-02"},
        )
        db.execute(
            text(
                "INSERT INTO robot_acks (session_id, seq, command, robot_ms, acked_at) VALUES (:s, 1, 'move', 900, :t)"
            ),
            {"s": session_id, "t": "2026-01-02"},
        )
        with pytest.raises(sa.exc.IntegrityError), db.begin_nested():  # one ack per command
            db.execute(
                text("INSERT INTO robot_acks (session_id, seq, command, acked_at) VALUES (:s, 1, 'move', :t)"),
                {"s": session_id, "t": "2026-01-02"},
            )
    engine.dispose()


def test_the_analysis_migration_keeps_studies_with_default_thresholds_and_stores_new_ones(data_dir_database):
    from app.db.engine import make_session_factory
    from app.services.data import quality

    command.upgrade(alembic_config(data_dir_database), "0007")
    engine = create_engine(data_dir_database)
    with engine.begin() as db:
        for name in ("old", "other"):
            insert_study(db, {**KEPT_STUDY, "name": name})
        ids = db.execute(text("SELECT id FROM studies ORDER BY name")).scalars().all()
    upgrade_to_head(data_dir_database)
    app_engine = make_engine(data_dir_database)
    factory = make_session_factory(app_engine)
    other, old = ids[1], ids[0]
    assert quality.study_thresholds(factory, old) == quality.Thresholds()  # as they were analysed before
    chosen = quality.Thresholds(fast_ms=150, pause_ms=20_000, min_agreement=0.6, max_fast_share=0.5)
    quality.set_study_thresholds(factory, old, chosen)
    quality.set_study_thresholds(factory, old, chosen)  # stored again: replaced, not duplicated
    assert quality.thresholds_by_study(factory) == {old: chosen}
    assert quality.study_thresholds(factory, other) == quality.Thresholds()
    with engine.connect() as db:
        assert db.execute(text("SELECT description FROM studies")).scalars().all() == ["kept", "kept"]
    app_engine.dispose()
    command.downgrade(alembic_config(data_dir_database), "0007")
    assert "study_quality_thresholds" not in sa.inspect(engine).get_table_names()
    engine.dispose()


def test_the_entry_migration_gives_each_study_its_own_key_and_leaves_sessions_as_they_were(data_dir_database):
    command.upgrade(alembic_config(data_dir_database), "0007")
    engine = create_engine(data_dir_database)
    with engine.begin() as db:
        robot_and_refusals = {
            "atfq_state": "recorded",
            "robot_wait": False,
            "robot_timeout_s": 30,
            "robot_shows_position": False,
            "max_refusals_per_question": 20,
        }
        first = insert_study(db, {**STUDY_0004, **robot_and_refusals, "name": "first"})
        insert_study(db, {**STUDY_0004, **robot_and_refusals, "name": "second"})
        session = {
            **RUNNING_SESSION,
            "study_id": first,
            "map_art": "\n".join(DEFAULT_MAP.art),
            "atfq_state": "recorded",
            "events_count": 3,
            "url_params": '{"PROLIFIC_PID": "p"}',
            "last_activity_at": "2026-01-01",
        }
        insert_row(db, "participant_sessions", session)
    upgrade_to_head(data_dir_database)
    with engine.connect() as db:
        studies = db.execute(
            text(
                "SELECT entry_key, entry_state, count_inactive, completion_code_mode, seed_policy, idle_limit_min"
                " FROM studies ORDER BY id"
            )
        ).all()
        session = db.execute(
            text("SELECT status, platform, platform_id, idle_limit_s, url_params FROM participant_sessions")
        ).one()
    engine.dispose()
    keys = [row[0] for row in studies]
    assert len(set(keys)) == 2 and all(len(key) >= 22 for key in keys)
    assert [tuple(row[1:]) for row in studies] == [("open", True, "random", "random", 30)] * 2
    # a session from before: no platform columns, no idle limit, so it does not time out on the upgrade
    assert tuple(session[:4]) == ("running", None, None, None)
    from app.db.engine import make_session_factory
    from app.services.studies.entry import join

    factory = make_session_factory(make_engine(data_dir_database))
    assert join(factory, keys[0], {"PROLIFIC_PID": "p"}).created  # the old url_params are not a platform id


def test_the_protocol_migration_keeps_studies_and_sessions_and_they_walk_the_default_protocol(data_dir_database):
    command.upgrade(alembic_config(data_dir_database), "0007")
    engine = create_engine(data_dir_database)
    with engine.begin() as db:
        insert_study_and_session(db, KEPT_STUDY, {**RUNNING_SESSION, "atfq_state": "recorded", "status": "finished"})
    upgrade_to_head(data_dir_database)
    with engine.begin() as db:
        assert db.execute(text("SELECT description, protocol FROM studies")).one() == ("kept", None)
        kept = db.execute(
            text("SELECT status, answers_count, consent_choice, consent_at, questionnaire_at FROM participant_sessions")
        ).one()
        assert tuple(kept) == ("finished", 3, None, None, None)
        session_id = db.execute(text("SELECT id FROM participant_sessions")).scalar()
        db.execute(
            text("INSERT INTO page_visits (session_id, page, entered_at) VALUES (:s, 'training', :t)"),
            {"s": session_id, "t": "2026-01-02"},
        )
        with pytest.raises(sa.exc.IntegrityError), db.begin_nested():  # one row per page
            db.execute(
                text("INSERT INTO page_visits (session_id, page, entered_at) VALUES (:s, 'training', :t)"),
                {"s": session_id, "t": "2026-01-03"},
            )
        db.execute(
            text(
                "INSERT INTO questionnaire_answers (session_id, item_id, item_type, value_number, answered_at)"
                " VALUES (:s, 'tlx_mental', 'tlx', 40, :t)"
            ),
            {"s": session_id, "t": "2026-01-02"},
        )
    command.downgrade(alembic_config(data_dir_database), "0007")
    with engine.begin() as db:
        assert "page_visits" not in sa.inspect(db).get_table_names()
        assert db.execute(text("SELECT status FROM participant_sessions")).scalar() == "finished"
    engine.dispose()


def test_the_snapshot_migration_keeps_sessions_and_takes_one_snapshot_each(data_dir_database):
    command.upgrade(alembic_config(data_dir_database), "0007")
    engine = create_engine(data_dir_database)
    with engine.begin() as db:
        insert_study_and_session(db, KEPT_STUDY, RUNNING_SESSION)
    upgrade_to_head(data_dir_database)
    with engine.begin() as db:
        assert db.execute(text("SELECT answers_count, events_count FROM participant_sessions")).one() == (3, 9)
        session_id = db.execute(text("SELECT id FROM participant_sessions")).scalar()
        insert = text(
            "INSERT INTO agent_snapshots (session_id, answers_count, app_version, data, created_at)"
            " VALUES (:s, 2, 'v', :d, '2026-01-02')"
        )
        db.execute(insert, {"s": session_id, "d": b"\x00\xff"})
        assert db.execute(text("SELECT data FROM agent_snapshots")).scalar() == b"\x00\xff"
        with pytest.raises(sa.exc.IntegrityError), db.begin_nested():  # one snapshot per session
            db.execute(insert, {"s": session_id, "d": b"x"})
    engine.dispose()


def test_the_divergence_migration_keeps_sessions_runs_and_answers_with_no_machine_or_digest(data_dir_database):
    command.upgrade(alembic_config(data_dir_database), "0012_headroom")
    engine = create_engine(data_dir_database)
    with engine.begin() as db:
        db.execute(
            text(
                "INSERT INTO studies (name, description, answer_check, algorithms, setting, created_at)"
                " VALUES ('s', 'kept', 'retry', '[\"jpal\"]', 'conservative', '2026-01-01')"
            )
        )
        db.execute(
            text(
                "INSERT INTO participant_sessions (study_id, token_hash, label, algorithm, setting, p_btfq, p_rec,"
                " p_atfq, map_art, seed, answer_check, numerics, status, completion_code, answers_count,"
                " events_count, misses, excluded, url_params, created_at) VALUES ((SELECT id FROM studies), 'h', '',"
                " 'jpal', 'conservative', 0.95, 0.8, 0.8, 'A', 1, 'retry', 'fast', 'running', 'C', 1, 3, 0, false,"
                " '{}', '2026-01-01')"
            )
        )
        db.execute(
            text(
                "INSERT INTO session_answers (session_id, query_index, kind, response_ms, agreed, received_at)"
                " VALUES ((SELECT id FROM participant_sessions), 0, 'episode_gate', 5, true, '2026-01-01')"
            )
        )
        db.execute(
            text(
                "INSERT INTO simulation_runs (label, algorithm, setting, p_btfq, p_rec, p_atfq, trials, seed,"
                " source, status, trials_done, created_at) VALUES ('r', 'jpal', 'conservative', 0.95, 0.8, 0.8,"
                " 2, 0, 'cli', 'finished', 2, '2026-01-01')"
            )
        )
    upgrade_to_head(data_dir_database)
    with engine.begin() as db:
        session = db.execute(text("SELECT answers_count, machine, replay_skips FROM participant_sessions")).one()
        assert session == (1, None, None)
        assert db.execute(text("SELECT kind, query_digest FROM session_answers")).one() == ("episode_gate", None)
        assert db.execute(text("SELECT label, machine FROM simulation_runs")).one() == ("r", None)
    engine.dispose()


def test_the_newest_script_s_revision_is_alembic_s_head(data_dir_database):
    head = ScriptDirectory.from_config(alembic_config(data_dir_database)).get_current_head()
    assert newest_revision() == head


CHECK_UPGRADE = """
import sys
from app.db.migrate import stored_revision, upgrade_to_head
upgrade_to_head(sys.argv[1])
print(stored_revision(sys.argv[1]), "alembic" in sys.modules)
"""


def _upgrade_in_a_new_process(url: str) -> list[str]:
    done = subprocess.run(
        [sys.executable, "-c", CHECK_UPGRADE, url], cwd=PROJECT_ROOT, capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.split()


@pytest.mark.subprocess
def test_a_database_at_head_is_checked_without_alembic_and_an_older_one_is_upgraded(data_dir_database):
    command.upgrade(alembic_config(data_dir_database), "0007")
    assert _upgrade_in_a_new_process(data_dir_database) == [newest_revision(), "True"]  # migrated by Alembic
    engine = make_engine(data_dir_database)
    assert set(sa.inspect(engine).get_table_names()) == {"alembic_version", *Base.metadata.tables}
    engine.dispose()
    assert _upgrade_in_a_new_process(data_dir_database) == [newest_revision(), "False"]  # one query, no Alembic
