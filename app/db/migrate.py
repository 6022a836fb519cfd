"""Bring a database's schema to the newest Alembic revision."""

from __future__ import annotations

from alembic import command
from alembic.config import Config

from app.db.engine import create_private_sqlite_file
from app.resources import migrations_dir


def alembic_config(url: str) -> Config:
    # migrations/alembic.ini ships in the package (app.migrations): script_location is its own folder
    config = Config(str(migrations_dir() / "alembic.ini"))
    config.set_main_option("script_location", str(migrations_dir()))
    config.attributes["url"] = url
    return config


def upgrade_to_head(url: str) -> None:
    create_private_sqlite_file(url)  # before Alembic's own engine creates it world-readable
    command.upgrade(alembic_config(url), "head")
