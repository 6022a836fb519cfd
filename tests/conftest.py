import gc
import os
from collections.abc import Iterator

import pytest
import torch

from tests import databases

# A test that requests one of these touches a database; `pytest -m database` selects them all
# (the PostgreSQL pass, see scripts/with-postgres.sh).
DATABASE_FIXTURES = {"fresh_database", "database_url", "data_dir_database"}


def pytest_configure(config: pytest.Config) -> None:
    # Each test makes its own database (tests/databases.py); nothing may use the server's own.
    os.environ.pop("JPAL_DATABASE_URL", None)


def pytest_report_header() -> str:
    return databases.describe()


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        sqlite_only = item.get_closest_marker("sqlite_only")
        if sqlite_only is not None or DATABASE_FIXTURES & set(getattr(item, "fixturenames", ())):
            item.add_marker(pytest.mark.database)
        if sqlite_only is not None and databases.ON_POSTGRES:
            item.add_marker(pytest.mark.skip(reason=f"SQLite only: {sqlite_only.args[0]}"))


@pytest.fixture(autouse=True, scope="module")
def _survivors_frozen_after_each_module() -> Iterator[None]:
    """After each test module, collect its garbage and freeze what survives (torch, the imported
    libraries, caches): the cyclic collector then never walks them again. Without this, its full
    collections walk an ever larger heap as the suite goes on, and allocation-heavy tests late in
    the run (the analysis tables) took five times as long as alone."""
    yield
    gc.collect()
    gc.freeze()


@pytest.fixture(autouse=True, scope="session")
def _one_torch_thread() -> None:
    # As in the simulation workers: results must not depend on the thread count.
    torch.set_num_threads(1)


@pytest.fixture(scope="session")
def fresh_database():
    """``fresh_database(sqlite_file)``: a context manager giving a new empty database's URL (for
    fixtures of any scope; see tests/databases.py)."""
    return databases.fresh_database


@pytest.fixture(scope="session")
def migrated_template(tmp_path_factory) -> Iterator[databases.MigratedTemplate]:
    template = databases.MigratedTemplate(tmp_path_factory.mktemp("template"))
    yield template
    template.drop()


@pytest.fixture
def database_url(tmp_path, migrated_template):
    """A new database at the newest schema, as `jpal serve` would leave it (a copy of one
    database migrated once per run; see tests/databases.py)."""
    with migrated_template.new_database(tmp_path / "test.sqlite3") as url:
        yield url


@pytest.fixture
def data_dir_database(tmp_path, fresh_database):
    """The (empty) database of a `jpal` subprocess whose data directory is ``tmp_path`` and whose
    environment is ``databases.jpal_env(tmp_path, data_dir_database)``."""
    with fresh_database(databases.data_dir_sqlite(tmp_path)) as url:
        yield url


@pytest.fixture
def manager(database_url):
    from app.db.engine import make_engine, make_session_factory
    from app.services.participant import SessionManager

    engine = make_engine(database_url)
    yield SessionManager(make_session_factory(engine))
    engine.dispose()


@pytest.fixture
def client(manager, tmp_path):
    from fastapi.testclient import TestClient

    from app.config import Settings
    from app.web.app import create_app

    settings = Settings(data_dir=tmp_path, base_url="http://testserver")
    with TestClient(create_app(settings, manager)) as test_client:
        yield test_client
