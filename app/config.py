"""Runtime settings, from environment variables prefixed ``JPAL_`` (pydantic-settings)."""

from __future__ import annotations

import secrets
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
    secret_key: str | None = None  # signs dashboard cookies; kept in DATA_DIR/secret_key if unset
    metrics_public: bool = False  # /metrics for anyone (else experimenters and the metrics token)
    metrics_token: str | None = None  # `Authorization: Bearer ...` for a Prometheus scraper

    def sqlalchemy_url(self) -> str:
        if self.database_url:
            return self.database_url
        return f"sqlite:///{(self.data_dir / 'jpal.sqlite3').resolve()}"

    def cookie_secret(self) -> str:
        """The signing key: JPAL_SECRET_KEY, else one made once and kept in the data directory,
        so that logins survive a restart."""
        if self.secret_key:
            return self.secret_key
        path = self.data_dir / "secret_key"
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(secrets.token_urlsafe(48), encoding="utf-8")
            path.chmod(0o600)
        return path.read_text(encoding="utf-8").strip()


@lru_cache
def get_settings() -> Settings:
    return Settings()
