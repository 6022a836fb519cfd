"""Runtime settings, from environment variables prefixed ``JPAL_`` (pydantic-settings)."""

from __future__ import annotations

import os
import secrets
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.services.participant.answer_limits import DEFAULT_ANSWER_BURST, DEFAULT_ANSWERS_PER_SECOND


class Settings(BaseSettings):
    """``JPAL_DATABASE_URL`` selects any SQLAlchemy URL (e.g. PostgreSQL); by default a SQLite
    file in ``JPAL_DATA_DIR``. ``JPAL_BASE_URL`` is the public address printed in links (`jpal
    serve` without it uses the address it serves on; links never follow a request's Host)."""

    model_config = SettingsConfigDict(env_prefix="JPAL_")

    database_url: str | None = None
    # Relative on purpose (`make run` and a checkout keep their data in ./data), so `jpal serve`
    # and `jpal config` warn when it is left unset: another folder would mean another database.
    data_dir: Path = Path("data")
    base_url: str = "http://127.0.0.1:8000"
    secret_key: str | None = None  # signs dashboard cookies; kept in DATA_DIR/secret_key if unset
    # answers one participant session may send per second, and in a burst (app.services.participant.answer_limits)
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


ALL_ADDRESSES = ("0.0.0.0", "::", "", "[::]")  # nosec B104 # compared with, not bound to
# What a container runtime leaves behind (Docker, Podman), or says in the environment.
CONTAINER_MARKERS = (Path("/.dockerenv"), Path("/run/.containerenv"))


@dataclass(frozen=True)
class ShownSetting:
    """One line of `jpal config`: the variable, its effective value (secrets not shown) and
    where it came from (the environment, or the default)."""

    variable: str
    value: str
    source: str


def effective_settings(settings: Settings) -> list[ShownSetting]:
    """Every JPAL_ setting as the server would use it; secret values are never shown."""
    given = settings.model_fields_set
    secret_path = settings.data_dir / "secret_key"
    shown = {
        "database_url": _hide_password(settings.database_url)
        if settings.database_url
        else f"not set: {settings.sqlalchemy_url()}",
        "data_dir": f"{settings.data_dir} = {settings.data_dir.resolve()}",
        "base_url": settings.base_url if "base_url" in given else "(the address `jpal serve` listens on)",
        "secret_key": "set (hidden)"
        if settings.secret_key
        else f"generated, kept in {secret_path.resolve()}" + ("" if secret_path.exists() else " (not made yet)"),
        "answer_rate": str(settings.answer_rate),
        "answer_burst": str(settings.answer_burst),
        "metrics_public": str(settings.metrics_public).lower(),
        "metrics_token": "set (hidden)" if settings.metrics_token else "not set",
    }
    return [
        ShownSetting(f"JPAL_{name.upper()}", value, "environment" if name in given else "default")
        for name, value in shown.items()
    ]


def _hide_password(url: str) -> str:
    from sqlalchemy.engine import make_url

    try:
        return make_url(url).render_as_string(hide_password=True)
    except Exception:  # not a URL at all: show none of it, it may hold a password
        return "(set, but not a database URL)"


def config_warnings(settings: Settings, host: str = "127.0.0.1") -> list[str]:
    """The settings that work on a laptop and go wrong on a server, each said in one line."""
    given = settings.model_fields_set
    warnings = []
    if not settings.database_url and not settings.data_dir.is_absolute():
        warnings.append(
            f"the SQLite database is {settings.data_dir / 'jpal.sqlite3'} under the current folder "
            f"({Path.cwd()}): started from another folder, the server opens another, empty database; "
            "set JPAL_DATA_DIR to an absolute path (or JPAL_DATABASE_URL)"
        )
    relative_file = _relative_sqlite_file(settings.database_url)
    if relative_file is not None:
        warnings.append(
            f"JPAL_DATABASE_URL names the SQLite file {relative_file} relative to the current folder "
            f"({Path.cwd()}): started from another folder, the server opens another, empty database; "
            "write its absolute path (sqlite:////path/to/file)"
        )
    if host in ALL_ADDRESSES and "base_url" not in given:
        warnings.append(
            f"listening on all addresses ({host or '*'}) without JPAL_BASE_URL: links and the robot's "
            f"address would say http://{host or ALL_ADDRESSES[0]}:PORT; set JPAL_BASE_URL to the public address"
        )
    if not settings.secret_key and in_container() and not on_a_volume(settings.data_dir):
        warnings.append(
            f"the cookie-signing key is generated in {settings.data_dir.resolve()}, which is not a volume "
            "of this container: a new container logs everyone out; mount a volume there or set JPAL_SECRET_KEY"
        )
    if settings.metrics_public:
        warnings.append("JPAL_METRICS_PUBLIC=true: anyone who reaches the server reads /metrics")
    if host in ALL_ADDRESSES and settings.base_url.startswith("http://") and "base_url" in given:
        warnings.append(
            "JPAL_BASE_URL is http:// while listening on all addresses: serve it behind a reverse proxy "
            "with TLS (docs/deployment.md), or logins travel in clear"
        )
    return warnings


def _relative_sqlite_file(url: str | None) -> str | None:
    """The file of a SQLite URL when its path is relative (None for any other URL)."""
    if not url:
        return None
    from sqlalchemy.engine import make_url

    try:
        parsed = make_url(url)
    except Exception:  # not a URL: the engine says so when the server starts
        return None
    database = parsed.database or ""
    if parsed.get_backend_name() != "sqlite" or database in ("", ":memory:") or database.startswith("file:"):
        return None
    return None if Path(database).is_absolute() else database


def in_container() -> bool:
    # podman and systemd-nspawn set "container" (lower case) in the environment of PID 1 and its children
    runtime_says = os.environ.get("container") is not None  # noqa: SIM112 # its spelling, lower case
    return runtime_says or any(marker.exists() for marker in CONTAINER_MARKERS)


def on_a_volume(folder: Path) -> bool:
    """Whether ``folder`` or a folder above it (below /) is a mount point: a volume or bind mount."""
    path = folder.resolve()
    for candidate in (path, *path.parents):
        if candidate == Path("/"):
            return False
        if os.path.ismount(candidate):
            return True
    return False


@lru_cache
def get_settings() -> Settings:
    return Settings()
