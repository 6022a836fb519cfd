"""Engines and sessions, per backend.

SQLite gets WAL, synchronous=FULL, foreign keys and a busy timeout on every connection, and write
transactions start with BEGIN IMMEDIATE so that two writers queue on the busy timeout instead of
failing halfway through a transaction. That lock makes SQLite's writers run one at a time.

PostgreSQL runs writers concurrently (READ COMMITTED), so the queries lock what a writer reads
and then changes (``SELECT ... FOR NO KEY UPDATE``; SQLite leaves the clause out) and the unique
constraints catch doubled rows. Its connections come from a bounded pool, are pinged before use
(a restarted server or a dropped connection costs a reconnect, not a failed request) and talk UTC.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from sqlalchemy import URL, Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

SQLITE_BUSY_TIMEOUT_MS = 10_000
READ_ONLY = "jpal_read_only"  # execution option: this transaction only reads (SQLite takes no write lock)

# Per process. The server's thread pool has 40 threads, but a request holds a connection only for
# its short transactions (training happens outside them); 20 connections per process leave room
# for several `jpal serve` workers under PostgreSQL's default max_connections of 100.
POSTGRES_POOL = {"pool_size": 10, "max_overflow": 10, "pool_timeout": 30, "pool_recycle": 1800}
POSTGRES_CONNECT = {"options": "-c timezone=UTC", "connect_timeout": 10, "application_name": "jpal"}


def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
    dbapi_connection.isolation_level = None  # we issue BEGIN ourselves (see _begin_immediate)
    cursor = dbapi_connection.cursor()
    cursor.execute("PRAGMA journal_mode=WAL")
    cursor.execute("PRAGMA synchronous=FULL")
    cursor.execute("PRAGMA foreign_keys=ON")
    cursor.execute(f"PRAGMA busy_timeout={SQLITE_BUSY_TIMEOUT_MS}")
    cursor.close()


def _begin_immediate(connection: Any) -> None:
    # Readers need no write lock under WAL; writers take it up front, so that a transaction never
    # fails halfway with "database is locked" when it first writes.
    read_only = connection.get_execution_options().get(READ_ONLY, False)
    connection.exec_driver_sql("BEGIN" if read_only else "BEGIN IMMEDIATE")


def make_engine(url: str) -> Engine:
    """An engine for any SQLAlchemy URL, set up as described above for SQLite and PostgreSQL."""
    parsed = make_url(url)
    backend = parsed.get_backend_name()
    try:
        if backend == "sqlite":
            return _sqlite_engine(parsed)
        if backend == "postgresql":
            return _postgresql_engine(parsed)
        return create_engine(parsed, pool_pre_ping=True)
    except ImportError as error:  # the URL names a driver that is not installed
        raise ValueError(f"no database driver for {parsed.drivername}: {error}") from error


def create_private_sqlite_file(url: str | URL) -> None:
    """Create a SQLite database file (and its directory) readable by its owner only, before
    SQLite would create it with the umask's mode (often 0644). SQLite gives its -wal and -shm
    files the database file's mode."""
    parsed = make_url(url) if isinstance(url, str) else url
    if parsed.get_backend_name() != "sqlite" or not parsed.database or parsed.database == ":memory:":
        return
    path = Path(parsed.database)
    if not path.parent.exists():
        path.parent.mkdir(parents=True, mode=0o700)
    if not path.exists():
        os.close(os.open(path, os.O_CREAT | os.O_WRONLY, 0o600))


def _sqlite_engine(url: URL) -> Engine:
    create_private_sqlite_file(url)
    engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": SQLITE_BUSY_TIMEOUT_MS / 1000})
    event.listen(engine, "connect", _sqlite_pragmas)
    event.listen(engine, "begin", _begin_immediate)
    return engine


def _postgresql_engine(url: URL) -> Engine:
    # What the URL's query string sets (e.g. ?application_name=...) wins over the defaults.
    connect_args = {name: value for name, value in POSTGRES_CONNECT.items() if name not in url.query}
    return create_engine(url, pool_pre_ping=True, connect_args=connect_args, **POSTGRES_POOL)


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)
