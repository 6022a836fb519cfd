import pytest
from sqlalchemy import select

from app.db.models import Experimenter
from app.services.accounts.users import (
    DEMO_USERNAME,
    AccountError,
    authenticate,
    create_user,
    reset_demo_experimenter,
    set_password,
)
from tests.databases import DataDir

PASSWORD = "correct horse battery"


@pytest.fixture
def factory(manager):
    return manager.session_factory


def stored(factory, username: str) -> Experimenter | None:
    with factory() as db:
        return db.scalar(select(Experimenter).where(Experimenter.username == username))


def test_a_created_user_has_only_an_argon2_hash_and_logs_in_with_the_password(factory):
    user_id = create_user(factory, "alice", PASSWORD)
    row = stored(factory, "alice")
    assert row.id == user_id and row.password_hash.startswith("$argon2id$") and PASSWORD not in row.password_hash
    assert row.last_login_at is None
    experimenter = authenticate(factory, "alice", PASSWORD)
    assert experimenter is not None and experimenter.id == user_id
    assert stored(factory, "alice").last_login_at is not None


@pytest.mark.parametrize(("username", "password"), [("alice", "wrong password"), ("bob", PASSWORD), ("alice", "")])
def test_a_wrong_password_or_an_unknown_name_is_refused(factory, username, password):
    create_user(factory, "alice", PASSWORD)
    assert authenticate(factory, username, password) is None
    assert stored(factory, "alice").last_login_at is None


def test_a_duplicate_name_is_refused_with_a_one_line_error(factory):
    create_user(factory, "alice", PASSWORD)
    with pytest.raises(AccountError, match="already exists"):
        create_user(factory, "alice", "another password")
    assert authenticate(factory, "alice", PASSWORD) is not None


@pytest.mark.parametrize(
    ("username", "password", "message"),
    [("", PASSWORD, "user name"), ("al ice", PASSWORD, "user name"), ("x" * 101, PASSWORD, "user name"),
     ("alice", "short", "password"), ("alice", "p" * 1025, "password")],
)  # fmt: skip
def test_bad_names_and_passwords_are_refused(factory, username, password, message):
    with pytest.raises(AccountError, match=message):
        create_user(factory, username, password)
    assert stored(factory, username) is None


def test_the_demo_account_gets_a_fresh_password_each_time(factory):
    first = reset_demo_experimenter(factory)
    second = reset_demo_experimenter(factory)
    assert first != second and len(second) >= 16
    assert authenticate(factory, DEMO_USERNAME, first) is None
    assert authenticate(factory, DEMO_USERNAME, second) is not None


def test_set_password_resets_an_existing_account(factory):
    user_id = create_user(factory, "alice", PASSWORD)
    assert set_password(factory, "alice", "a new password") == user_id
    assert authenticate(factory, "alice", PASSWORD) is None
    assert authenticate(factory, "alice", "a new password") is not None


@pytest.mark.subprocess
def test_cli_create_user_reads_the_password_from_stdin_and_refuses_a_duplicate(tmp_path, data_dir_database):
    data_dir = DataDir(tmp_path, data_dir_database)
    created = data_dir.jpal("admin", "create-user", "carol", stdin=PASSWORD + "\n")
    assert created.returncode == 0, created.stderr
    assert "carol" in created.stdout and PASSWORD not in created.stdout
    from app.db.engine import make_engine, make_session_factory

    engine = make_engine(data_dir_database)
    assert authenticate(make_session_factory(engine), "carol", PASSWORD) is not None
    engine.dispose()

    again = data_dir.jpal("admin", "create-user", "carol", "--password-stdin", stdin="whatever123\n")
    assert again.returncode != 0
    assert (
        again.stderr.count("\n") == 1 and again.stderr.startswith("jpal: error: ") and "already exists" in again.stderr
    )
