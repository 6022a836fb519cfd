"""Runtime settings, from environment variables prefixed ``JPAL_`` (pydantic-settings)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """``JPAL_DATABASE_URL`` selects any SQLAlchemy URL (e.g. PostgreSQL); by default a SQLite
    file in ``JPAL_DATA_DIR``. ``JPAL_BASE_URL`` is the public address printed in links."""

    model_config = SettingsConfigDict(env_prefix="JPAL_")

    database_url: str | None = None
    data_dir: Path = Path("data")
    base_url: str = "http://127.0.0.1:8000"

    def sqlalchemy_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'jpal.sqlite3').resolve()}"


@lru_cache
def get_settings() -> Settings:
    return Settings()
