"""The database a test runs against: a SQLite file of its own or, when JPAL_DATABASE_URL names a
PostgreSQL server (e.g. ``postgresql+psycopg://jpal@/postgres?host=/tmp/sock``, a role that may
create databases, and a database it can connect to), a database of its own on that server,
created empty under a unique name and dropped afterwards.

tests/conftest.py removes JPAL_DATABASE_URL from the environment once the tests start, so that
no ``Settings()`` and no ``jpal`` subprocess falls back on the server's own database: a ``jpal``
subprocess gets its test's database through ``jpal_env``.
"""

from __future__ import annotations

import os
import sqlite3
import subprocess
import sys
import uuid
from collections.abc import Iterator
from contextlib import closing, contextmanager
from dataclasses import dataclass
from functools import cache
from pathlib import Path

from sqlalchemy import URL, Engine, create_engine
from sqlalchemy.engine import make_url
from sqlalchemy.pool import NullPool

PROJECT_ROOT = Path(__file__).resolve().parents[1]


def _postgres_server(url: str | None) -> URL | None:
    if not url:
        return None
    parsed = make_url(url)
    return parsed if parsed.get_backend_name() == "postgresql" else None


POSTGRES_SERVER = _postgres_server(os.environ.get("JPAL_DATABASE_URL"))
ON_POSTGRES = POSTGRES_SERVER is not None


def describe() -> str:
    """One line for the test report's header."""
    if POSTGRES_SERVER is None:
        return "database: a SQLite file per test"
    return f"database: PostgreSQL at {POSTGRES_SERVER.render_as_string()}, a new database per test"


@cache
def _admin() -> Engine:
    assert POSTGRES_SERVER is not None
    # CREATE/DROP DATABASE cannot run inside a transaction; no pool, so nothing stays connected.
    return create_engine(POSTGRES_SERVER, isolation_level="AUTOCOMMIT", poolclass=NullPool)


@contextmanager
def fresh_database(sqlite_file: Path) -> Iterator[str]:
    """The URL of a new, empty database: the SQLite file ``sqlite_file`` (created on first use),
    or a new PostgreSQL database that is dropped on exit (after whoever used it has disposed of
    their engines; connections left over are closed by the server)."""
    if POSTGRES_SERVER is None:
        yield f"sqlite:///{sqlite_file.resolve()}"
        return
    with _postgres_database() as url:
        yield url


@contextmanager
def _postgres_database(template: str | None = None) -> Iterator[str]:
    """A new database on the PostgreSQL server (a copy of ``template`` if given), dropped on exit."""
    name = f"jpal_test_{uuid.uuid4().hex[:16]}"
    copied = f' TEMPLATE "{template}"' if template else ""
    with _admin().connect() as connection:
        connection.exec_driver_sql(f'CREATE DATABASE "{name}"{copied}')
    try:
        yield _postgres_url(name)
    finally:
        _drop_postgres_database(name)


def _drop_postgres_database(name: str) -> None:
    with _admin().connect() as connection:
        connection.exec_driver_sql(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def _postgres_url(name: str) -> str:
    assert POSTGRES_SERVER is not None
    return POSTGRES_SERVER.set(database=name).render_as_string(hide_password=False)


class MigratedTemplate:
    """One database migrated to the newest schema once per test run, copied for each test that
    wants a migrated database (``new_database``): a copy takes a few milliseconds where running
    the migrations took 0.3 s on SQLite and 0.4 s on PostgreSQL, for each of hundreds of tests.
    The migrations themselves are tested in tests/db, from empty databases."""

    def __init__(self, directory: Path) -> None:
        self._directory = directory
        self._url: str | None = None
        self._name = f"jpal_template_{uuid.uuid4().hex[:16]}"

    def _template_url(self) -> str:
        if self._url is None:
            from app.db.migrate import upgrade_to_head

            if POSTGRES_SERVER is None:
                url = f"sqlite:///{(self._directory / 'template.sqlite3').resolve()}"
            else:
                with _admin().connect() as connection:
                    connection.exec_driver_sql(f'CREATE DATABASE "{self._name}"')
                url = _postgres_url(self._name)
            upgrade_to_head(url)  # its engines are disposed: nothing stays connected to the template
            self._url = url
        return self._url

    @contextmanager
    def new_database(self, sqlite_file: Path) -> Iterator[str]:
        """Like ``fresh_database``, but the new database is already at the newest schema."""
        template = self._template_url()
        if POSTGRES_SERVER is None:
            _copy_sqlite(Path(make_url(template).database or ""), sqlite_file)
            yield f"sqlite:///{sqlite_file.resolve()}"
            return
        with _postgres_database(template=self._name) as url:
            yield url

    def drop(self) -> None:
        if POSTGRES_SERVER is not None and self._url is not None:
            _drop_postgres_database(self._name)


def _copy_sqlite(source: Path, target: Path) -> None:
    """``source`` into a new owner-only file ``target`` by SQLite's backup API, page for page."""
    from app.db.engine import create_private_sqlite_file

    create_private_sqlite_file(f"sqlite:///{target.resolve()}")
    with closing(sqlite3.connect(source)) as original, closing(sqlite3.connect(target)) as copy:
        original.backup(copy)


def data_dir_sqlite(data_dir: Path) -> Path:
    """The SQLite file a `jpal` process with JPAL_DATA_DIR=``data_dir`` uses by default."""
    return data_dir / "jpal.sqlite3"


def jpal_env(data_dir: Path, database_url: str, **extra: str) -> dict[str, str]:
    """The environment of a `jpal` subprocess working in ``data_dir`` on ``database_url``: a SQLite
    URL must be the data directory's default file (the command finds it from JPAL_DATA_DIR), any
    other goes in JPAL_DATABASE_URL. Other JPAL_* variables of the test run are left out."""
    env = {name: value for name, value in os.environ.items() if not name.startswith("JPAL_")}
    env["JPAL_DATA_DIR"] = str(data_dir)
    if make_url(database_url).get_backend_name() == "sqlite":
        expected = f"sqlite:///{data_dir_sqlite(data_dir).resolve()}"
        assert database_url == expected, f"{database_url} is not the data directory's database {expected}"
    else:
        env["JPAL_DATABASE_URL"] = database_url
    return {**env, **extra}


@dataclass(frozen=True)
class DataDir:
    """A `jpal` data directory and the database its commands use."""

    path: Path
    database_url: str

    def env(self, **extra: str) -> dict[str, str]:
        return jpal_env(self.path, self.database_url, **extra)

    def jpal(self, *args: str, stdin: str = "") -> subprocess.CompletedProcess[str]:
        """Run ``jpal ARGS`` (as ``python -m app.cli``) on this data directory, from the project root."""
        return subprocess.run(
            [sys.executable, "-m", "app.cli", *args],
            input=stdin,
            capture_output=True,
            text=True,
            timeout=120,
            env=self.env(),
            cwd=PROJECT_ROOT,
        )


@contextmanager
def fresh_data_dir(path: Path) -> Iterator[DataDir]:
    """``path`` as a data directory with a new, empty database (see ``fresh_database``)."""
    with fresh_database(data_dir_sqlite(path)) as url:
        yield DataDir(path, url)
