"""Alembic environment: the URL is the app's (or ``-x url=...``); batch mode for SQLite."""

from __future__ import annotations

from alembic import context
from sqlalchemy import Connection

from app.config import get_settings
from app.db.engine import make_engine
from app.db.models import Base

config = context.config
MIGRATION_LOCK_KEY = 7_215_339_412  # any constant the app uses for nothing else


def _url() -> str:
    explicit = config.attributes.get("url") or context.get_x_argument(as_dictionary=True).get("url")
    return str(explicit) if explicit else get_settings().sqlalchemy_url()


def run_migrations_offline() -> None:
    context.configure(url=_url(), target_metadata=Base.metadata, literal_binds=True, render_as_batch=True)
    with context.begin_transaction():
        context.run_migrations()


def run_migrations_online() -> None:
    connection = config.attributes.get("connection")
    if connection is not None:
        _run(connection)
        return
    engine = make_engine(_url())
    with engine.connect() as connection:
        _run(connection)
    engine.dispose()


def _run(connection: Connection) -> None:
    # transactional_ddl on SQLite too (Alembic's default there is off): the whole upgrade is one
    # BEGIN IMMEDIATE transaction, so a second migrator waits for it and then sees its revision,
    # instead of slipping in between a migration's DDL and its version update.
    context.configure(
        connection=connection, target_metadata=Base.metadata, render_as_batch=True, transactional_ddl=True
    )
    with context.begin_transaction():
        _one_migrator_at_a_time(connection)
        context.run_migrations()


def _one_migrator_at_a_time(connection: Connection) -> None:
    """On PostgreSQL, concurrent migrators (several `jpal` processes starting on a new database)
    queue on a transaction-scoped advisory lock; each then reads the revision the previous one
    committed. On SQLite the upgrade's one BEGIN IMMEDIATE transaction does this."""
    if connection.dialect.name == "postgresql":
        connection.exec_driver_sql(f"SELECT pg_advisory_xact_lock({MIGRATION_LOCK_KEY})")


if context.is_offline_mode():
    run_migrations_offline()
else:
    run_migrations_online()
