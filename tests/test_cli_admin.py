"""`jpal admin`: roles, the first-run admin, listing, disabling, password resets, ending logins
and sharing studies (real subprocesses on a real database)."""

from __future__ import annotations

import stat

import pytest

from app.db.engine import make_engine, make_session_factory
from app.services.accounts import dashboard_sessions
from app.services.accounts.users import authenticate
from tests.databases import fresh_data_dir

PASSWORD = "a good password"


@pytest.fixture
def data_dir(tmp_path):
    with fresh_data_dir(tmp_path) as directory:
        yield directory


def factory_of(data_dir):
    return make_session_factory(make_engine(data_dir.database_url))


def test_the_first_account_is_an_admin_then_experimenters_unless_a_role_is_given(data_dir):
    assert data_dir.jpal("admin", "create-user", "root", stdin=PASSWORD + "\n").stdout.startswith("created admin")
    assert "created experimenter" in data_dir.jpal("admin", "create-user", "eve", stdin=PASSWORD + "\n").stdout
    viewer = data_dir.jpal("admin", "create-user", "val", "--role", "viewer", stdin=PASSWORD + "\n")
    assert "created viewer" in viewer.stdout
    listed = data_dir.jpal("admin", "list-users").stdout.splitlines()
    assert [line.split("\t")[:3] for line in listed] == [
        ["eve", "experimenter", "active"],
        ["root", "admin", "active"],
        ["val", "viewer", "active"],
    ]
    bad = data_dir.jpal("admin", "create-user", "x", "--role", "owner", stdin=PASSWORD + "\n")
    assert bad.returncode != 0 and bad.stderr.startswith("jpal: error:") and len(bad.stderr.splitlines()) == 1


def test_disable_reset_password_and_revoke_end_logins(data_dir):
    data_dir.jpal("admin", "create-user", "eve", stdin=PASSWORD + "\n")
    factory = factory_of(data_dir)
    account = authenticate(factory, "eve", PASSWORD)
    assert account is not None
    first = dashboard_sessions.start(factory, account.id)
    assert "logged in" in data_dir.jpal("admin", "sessions", "eve").stdout
    assert "ended 1 logins" in data_dir.jpal("admin", "sessions", "eve", "--revoke").stdout
    assert dashboard_sessions.resolve(factory, first) is None

    second = dashboard_sessions.start(factory, account.id)
    reset = data_dir.jpal("admin", "reset-password", "eve", "--password-stdin", stdin="another password\n")
    assert reset.returncode == 0, reset.stderr
    assert dashboard_sessions.resolve(factory, second) is None
    assert authenticate(factory, "eve", PASSWORD) is None and authenticate(factory, "eve", "another password")

    third = dashboard_sessions.start(factory, account.id)
    assert data_dir.jpal("admin", "disable-user", "eve").returncode == 0
    assert (
        dashboard_sessions.resolve(factory, third) is None and authenticate(factory, "eve", "another password") is None
    )
    assert "disabled" in data_dir.jpal("admin", "list-users").stdout
    assert data_dir.jpal("admin", "disable-user", "eve", "--enable").returncode == 0
    assert authenticate(factory, "eve", "another password") is not None
    unknown = data_dir.jpal("admin", "sessions", "nobody", "--revoke")
    assert unknown.returncode == 1 and unknown.stderr == "jpal: error: no account named 'nobody'\n"


def test_sharing_a_study_and_the_database_file_is_owner_only(data_dir):
    data_dir.jpal("admin", "create-user", "eve", stdin=PASSWORD + "\n")
    assert data_dir.jpal("link", "--study", "shared one").returncode == 0
    shared = data_dir.jpal("admin", "share-study", "1", "eve")
    assert shared.returncode == 0 and "shared with 'eve'" in shared.stdout
    missing = data_dir.jpal("admin", "share-study", "99", "eve")
    assert missing.returncode == 1 and "no study has id 99" in missing.stderr
    if data_dir.database_url.startswith("sqlite"):
        database = data_dir.path / "jpal.sqlite3"
        assert stat.S_IMODE(database.stat().st_mode) == 0o600


def test_jpal_export_writes_owner_only_files(data_dir, tmp_path):
    assert data_dir.jpal("link").returncode == 0
    out = tmp_path / "export"
    assert data_dir.jpal("export", "--out", str(out)).returncode == 0
    assert {stat.S_IMODE(path.stat().st_mode) for path in out.iterdir()} == {0o600}


def test_jpal_export_writes_an_owner_only_bundle_and_preferences_file(data_dir, tmp_path):
    assert data_dir.jpal("link").returncode == 0
    bundle, preferences = tmp_path / "study.zip", tmp_path / "out" / "preferences.jsonl"
    exported = data_dir.jpal("export", "--bundle", str(bundle), "--preferences", str(preferences))
    assert exported.returncode == 0, exported.stderr
    assert stat.S_IMODE(bundle.stat().st_mode) == 0o600
    assert stat.S_IMODE(preferences.stat().st_mode) == 0o600
