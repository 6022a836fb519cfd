"""Bring a database's schema to the newest Alembic revision.

Every `jpal` command and every server start calls ``upgrade_to_head``. Almost always the database
is already there, so that case is answered by one query on ``alembic_version`` and Alembic is not
imported at all: importing it and loading its scripts took about 0.7 s of a server's start on the
slower 2-core machines. Any other answer (no table yet, an older revision, a revision this package
does not know) takes the full Alembic upgrade, which also holds the migration lock.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

from app.db.engine import create_private_sqlite_file
from app.resources import migrations_dir

if TYPE_CHECKING:
    from alembic.config import Config

# How every migration script names its own revision: `revision: str = "0012_headroom"`.
_REVISION_LINE = re.compile(r"""^revision(?:\s*:\s*str)?\s*=\s*["']([^"']+)["']""", re.MULTILINE)


def alembic_config(url: str) -> Config:
    from alembic.config import Config

    # migrations/alembic.ini ships in the package (app.migrations): script_location is its own folder
    config = Config(str(migrations_dir() / "alembic.ini"))
    config.set_main_option("script_location", str(migrations_dir()))
    config.attributes["url"] = url
    return config


def newest_revision() -> str:
    """The revision of the newest migration script: the scripts are numbered in the order they
    chain (tests/db/test_migrations.py checks that this is Alembic's own head)."""
    newest = max((migrations_dir() / "versions").glob("[0-9][0-9][0-9][0-9]_*.py"))
    found = _REVISION_LINE.search(newest.read_text(encoding="utf-8"))
    if found is None:
        raise RuntimeError(f"{newest.name} names no revision")
    return found.group(1)


def stored_revision(url: str) -> str | None:
    """The revision recorded in the database at ``url``; None when it has no Alembic table yet.
    A database that cannot be reached raises here as it would in Alembic."""
    from sqlalchemy import inspect, text

    from app.db.engine import make_engine

    engine = make_engine(url)
    try:
        with engine.connect() as connection:
            if not inspect(connection).has_table("alembic_version"):
                return None
            return connection.execute(text("SELECT version_num FROM alembic_version")).scalar_one_or_none()
    finally:
        engine.dispose()


def upgrade_to_head(url: str) -> None:
    create_private_sqlite_file(url)  # before Alembic's own engine creates it world-readable
    if stored_revision(url) == newest_revision():
        return
    from alembic import command

    command.upgrade(alembic_config(url), "head")
