"""`jpal config`: the effective settings, secrets hidden, and a warning per risky one."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path


def jpal_config(cwd: Path, *args: str, **env: str) -> subprocess.CompletedProcess[str]:
    clean = {name: value for name, value in os.environ.items() if not name.startswith("JPAL_")}
    return subprocess.run(
        [sys.executable, "-m", "app.cli", "config", *args],
        cwd=cwd,
        env={**clean, **env},
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_a_misconfigured_server_gets_a_warning_per_risk_and_no_secret_is_printed(tmp_path):
    shown = jpal_config(
        tmp_path,
        "--host",
        "0.0.0.0",  # nosec B104 # what the warnings are about
        "--strict",
        JPAL_METRICS_TOKEN="scrape-me-secret",
        JPAL_METRICS_PUBLIC="true",
    )
    assert shown.returncode == 1
    assert "JPAL_DATA_DIR" in shown.stdout and str(tmp_path / "data") in shown.stdout
    assert "JPAL_METRICS_TOKEN" in shown.stdout and "scrape-me-secret" not in shown.stdout + shown.stderr
    warnings = [line for line in shown.stderr.splitlines() if line.startswith("warning: ")]
    assert any("under the current folder" in line for line in warnings)
    assert any("without JPAL_BASE_URL" in line for line in warnings)
    assert any("JPAL_METRICS_PUBLIC" in line for line in warnings)
    assert not (tmp_path / "data" / "secret_key").exists()  # printing the settings makes nothing


def test_a_well_configured_server_has_no_warning(tmp_path):
    shown = jpal_config(
        tmp_path,
        "--host",
        "0.0.0.0",  # nosec B104
        "--strict",
        JPAL_DATA_DIR=str(tmp_path / "lab"),
        JPAL_BASE_URL="https://lab.example.org",
        JPAL_SECRET_KEY="a-long-secret-key-from-the-environment",
        JPAL_DATABASE_URL="postgresql+psycopg://jpal:db-password@db/jpal",
    )
    assert shown.returncode == 0, shown.stderr
    assert shown.stderr == ""
    assert "db-password" not in shown.stdout and "a-long-secret-key" not in shown.stdout
    assert "postgresql+psycopg://jpal:***@db/jpal" in shown.stdout and "[environment]" in shown.stdout


def test_a_relative_sqlite_file_in_the_database_url_is_a_warning(tmp_path):
    import app.config as config

    def warned(url: str) -> bool:
        settings = config.Settings(data_dir=tmp_path, database_url=url, base_url="https://lab.example.org")
        return any("relative to the current folder" in warning for warning in config.config_warnings(settings))

    assert warned("sqlite:///lab/jpal.sqlite3")
    assert not warned(f"sqlite:///{tmp_path}/jpal.sqlite3")
    assert not warned("sqlite:///:memory:")
    assert not warned("postgresql+psycopg://jpal@db/jpal")


def test_a_generated_key_in_a_container_without_a_volume_is_a_warning(monkeypatch):
    import app.config as config

    monkeypatch.setattr(config, "in_container", lambda: True)
    settings = config.Settings(data_dir=Path("/jpal-nowhere-data"), base_url="https://lab.example.org")
    assert any("not a volume" in warning for warning in config.config_warnings(settings, "0.0.0.0"))  # nosec B104
    keyed = settings.model_copy(update={"secret_key": "from-the-environment"})
    assert not any("not a volume" in warning for warning in config.config_warnings(keyed, "::"))
    monkeypatch.setattr(config.os.path, "ismount", lambda path: str(path) == "/jpal-nowhere-data")
    assert not any("not a volume" in warning for warning in config.config_warnings(settings, "::"))
