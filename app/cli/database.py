"""The configured database as the commands use it: migrated to the newest schema first, and its
failures said in one line."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from sqlalchemy.orm import Session, sessionmaker

    from app.config import Settings
    from app.services.participant import SessionManager


def migrated_session_factory(settings: Settings | None = None) -> sessionmaker[Session]:
    """Sessions on the database of ``settings`` (default: the configured one), migrated to the
    newest schema first. For the commands that only read and write rows: the participant
    services (and with them torch) are not imported, which took seconds off `jpal admin ...`."""
    from app.config import get_settings  # pydantic: not for `jpal --help` and usage errors
    from app.db.engine import make_engine, make_session_factory
    from app.db.migrate import upgrade_to_head

    url = (settings or get_settings()).sqlalchemy_url()
    upgrade_to_head(url)
    return make_session_factory(make_engine(url))


def migrated_manager(settings: Settings | None = None) -> SessionManager:
    """A session manager (the participant services) on the migrated database of ``settings``."""
    factory = migrated_session_factory(settings)  # a database that cannot be used fails before torch loads
    from app.services.participant import SessionManager

    return SessionManager(factory)


def safe_url(url: str) -> str:
    """The database URL with its password hidden."""
    from sqlalchemy.engine import make_url

    return make_url(url).render_as_string(hide_password=True)


def database_error(error: Exception) -> str | None:
    """One line for a database failure (a server that cannot be reached, a JPAL_DATABASE_URL that
    is not a database URL, a value the database refuses), None for any other error."""
    from sqlalchemy.exc import DBAPIError, SQLAlchemyError  # only once something failed: slow to import

    if not isinstance(error, SQLAlchemyError):
        return None
    cause = error.orig if isinstance(error, DBAPIError) else error
    lines = str(cause).strip().splitlines()
    return f"database: {lines[0] if lines else type(cause).__name__}"
