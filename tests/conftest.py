import _posixsubprocess
import gc
import os
import subprocess
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import torch

from tests import databases

# A test that requests one of these touches a database; `pytest -m database` selects them all
# (the PostgreSQL pass, see scripts/with-postgres.sh).
DATABASE_FIXTURES = {"fresh_database", "database_url", "data_dir_database"}

# The slow kinds of test, which `make check` (the fast lane) leaves out. Each is applied here, from
# where a test lives or what it requests, so that a new test gets its marker without asking:
#   e2e        everything in tests/e2e (a real `jpal serve` process: the `server` fixture)
#   browser    a test that requests Debian's chromium (the `browser` or `page` fixture)
#   crash      tests/e2e/test_crash.py (kills the server dozens of times)
#   postgres   @pytest.mark.postgres(reason): something only PostgreSQL has; skipped on SQLite
#   subprocess any other process: tests/test_cli*.py and tests/packaging as a whole, and the
#              tests elsewhere marked by hand (@pytest.mark.subprocess)
# A test that starts a process without one of the process kinds fails (_refuse_unmarked below), so
# no test can come to start one in the fast lane unnoticed.
PROCESS_KINDS = {"e2e", "browser", "crash", "subprocess"}
BROWSER_FIXTURES = {"browser", "page"}
TESTS = Path(__file__).resolve().parent


def _kinds_by_place(path: Path) -> set[str]:
    relative = path.relative_to(TESTS)
    kinds = set()
    if relative.parts[0] == "e2e":
        kinds.add("e2e")
    if relative == Path("e2e/test_crash.py"):
        kinds.add("crash")
    if relative.parts[0] == "packaging" or (len(relative.parts) == 1 and relative.name.startswith("test_cli")):
        kinds.add("subprocess")
    return kinds


def pytest_configure(config: pytest.Config) -> None:
    # Each test makes its own database (tests/databases.py); nothing may use the server's own.
    os.environ.pop("JPAL_DATABASE_URL", None)
    _build_matplotlib_font_cache()


def _build_matplotlib_font_cache() -> None:
    # Matplotlib's first import on a machine lists the fonts with `fc-list` (a process) and caches
    # them: done here, before any test runs, so that the first plotting test of a fresh machine
    # does not trip the process guard below.
    import matplotlib

    if not any(Path(matplotlib.get_cachedir()).glob("fontlist-*.json")):
        import matplotlib.font_manager


def pytest_report_header() -> str:
    return databases.describe()


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        fixtures = set(getattr(item, "fixturenames", ()))
        kinds = _kinds_by_place(Path(item.path))
        if BROWSER_FIXTURES & fixtures:
            kinds.add("browser")
        for kind in sorted(kinds):
            item.add_marker(getattr(pytest.mark, kind))
        sqlite_only = item.get_closest_marker("sqlite_only")
        postgres_only = item.get_closest_marker("postgres")
        if sqlite_only is not None or postgres_only is not None or DATABASE_FIXTURES & fixtures:
            item.add_marker(pytest.mark.database)
        if sqlite_only is not None and databases.ON_POSTGRES:
            item.add_marker(pytest.mark.skip(reason=f"SQLite only: {sqlite_only.args[0]}"))
        if postgres_only is not None and not databases.ON_POSTGRES:
            item.add_marker(pytest.mark.skip(reason=f"PostgreSQL only: {postgres_only.args[0]}"))


# Whether the running test may start processes (None outside a test: collection, the session's end).
_running_test_may_start_processes: bool | None = None


def _refuse_unmarked(start: Callable[..., Any]) -> Callable[..., Any]:
    def guarded(*args: Any, **kwargs: Any) -> Any:
        if _running_test_may_start_processes is False:
            pytest.fail(
                f"this test starts a process but carries none of the markers {sorted(PROCESS_KINDS)}:"
                " mark it @pytest.mark.subprocess (see tests/conftest.py)"
            )
        return start(*args, **kwargs)

    return guarded


# Every way a process starts: _posixsubprocess.fork_exec (multiprocessing's spawn looks it up on
# each call; subprocess binds it at import, as subprocess._fork_exec), os.posix_spawn (subprocess
# when it can) and os.fork.
_posixsubprocess.fork_exec = _refuse_unmarked(_posixsubprocess.fork_exec)
if hasattr(subprocess, "_fork_exec"):  # 3.11 to 3.13 have it; an older subprocess looked it up each call
    subprocess._fork_exec = _refuse_unmarked(subprocess._fork_exec)
for _name in ("fork", "posix_spawn", "posix_spawnp"):
    setattr(os, _name, _refuse_unmarked(getattr(os, _name)))


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None) -> Iterator[object]:
    """Set up, run and tear down ``item`` knowing whether it may start processes."""
    global _running_test_may_start_processes
    _running_test_may_start_processes = any(item.get_closest_marker(kind) for kind in PROCESS_KINDS)
    try:
        return (yield)
    finally:
        _running_test_may_start_processes = None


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
