"""Runtime settings, from environment variables prefixed ``JPAL_`` (pydantic-settings)."""

from __future__ import annotations

import secrets
from functools import lru_cache
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.services.answer_limits import DEFAULT_ANSWER_BURST, DEFAULT_ANSWERS_PER_SECOND


class Settings(BaseSettings):
    """``JPAL_DATABASE_URL`` selects any SQLAlchemy URL (e.g. PostgreSQL); by default a SQLite
    file in ``JPAL_DATA_DIR``. ``JPAL_BASE_URL`` is the public address printed in links (`jpal
    serve` without it uses the address it serves on; links never follow a request's Host)."""

    model_config = SettingsConfigDict(env_prefix="JPAL_")

    database_url: str | None = None
    data_dir: Path = Path("data")
    base_url: str = "http://127.0.0.1:8000"
    secret_key: str | None = None  # signs dashboard cookies; kept in DATA_DIR/secret_key if unset
    # answers one participant session may send per second, and in a burst (app.services.answer_limits)
    answer_rate: float = Field(default=DEFAULT_ANSWERS_PER_SECOND, gt=0)
    answer_burst: int = Field(default=DEFAULT_ANSWER_BURST, ge=1)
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
