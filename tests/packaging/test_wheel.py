"""The wheel works outside the source tree: built with `pip wheel .` (from a copy of the tree's
sources, so that no stale `build/` of the checkout goes into it), installed (not editable)
into a fresh venv in a temporary directory, `jpal serve` runs from there on a new SQLite file and
`jpal bot` plays a whole session against it.

To stay fast and offline, the fresh venv gets only the wheel (`--no-deps`); its dependencies
(torch, FastAPI, ...) come from this project's venv through a .pth file that appends that venv's
site-packages *after* the fresh venv's own. (`venv --system-site-packages` would not do: made from
a venv's python it sees the base interpreter's site-packages, not the project venv's.) The
project venv's editable install is not active there: its finder is a .pth file of that directory,
and .pth files are only run in site directories, so `app` can only come from the wheel; the test
checks that it does.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import sysconfig
import time
import tomllib
import zipfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import httpx
import pytest

PROJECT_ROOT = Path(__file__).resolve().parents[2]
PIP = [sys.executable, "-m", "pip"]


@dataclass
class Installed:
    wheel: Path
    python: Path
    jpal: Path
    home: Path  # a working directory outside the repository

    def env(self, **extra: str) -> dict[str, str]:
        env = {key: value for key, value in os.environ.items() if not key.startswith("JPAL_")}
        env.pop("PYTHONPATH", None)
        return {**env, "JPAL_DATA_DIR": str(self.home / "data"), **extra}

    def run(self, *args: str, timeout: float = 180, **extra: str) -> str:
        done = subprocess.run(
            [str(self.jpal), *args],
            cwd=self.home,
            env=self.env(**extra),
            capture_output=True,
            text=True,
            timeout=timeout,
        )
        assert done.returncode == 0, done.stderr
        return done.stdout


def _project_version() -> str:
    return str(tomllib.loads((PROJECT_ROOT / "pyproject.toml").read_text())["project"]["version"])


# What the wheel is built from: pyproject.toml, its readme and the folders its package dirs map
# in (read from it, so that a data folder added there is copied too).
_PACKAGE_DIRS = tomllib.loads((PROJECT_ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
SOURCE = ("pyproject.toml", "README.md", *sorted({folder.split("/")[0] for folder in _PACKAGE_DIRS.values()}))


def _source_copy(root: Path) -> Path:
    """A copy of the files the wheel is built from. `pip wheel .` builds in the tree it is given
    and setuptools reuses that tree's `build/`, so a checkout's stale `build/lib` (a file since
    deleted or renamed) would end up in the wheel; a fresh copy has no `build/`."""
    copy = root / "source"
    for name in SOURCE:
        source = PROJECT_ROOT / name
        if source.is_dir():
            shutil.copytree(source, copy / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            copy.mkdir(exist_ok=True)
            shutil.copy2(source, copy / name)
    return copy


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Installed]:
    root = tmp_path_factory.mktemp("wheel")
    built = subprocess.run(
        [*PIP, "wheel", "--quiet", "--no-deps", "--wheel-dir", str(root / "dist"), str(_source_copy(root))],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert built.returncode == 0, built.stderr
    (wheel,) = (root / "dist").glob("jpal_ha_lab-*.whl")
    venv = root / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    python = venv / "bin" / "python"
    subprocess.run([*PIP, "--python", str(python), "install", "--quiet", "--no-deps", str(wheel)], check=True)
    site = subprocess.run(
        [str(python), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    Path(site, "zz_project_dependencies.pth").write_text(sysconfig.get_path("purelib") + "\n")
    home = root / "elsewhere"
    home.mkdir()
    yield Installed(wheel, python, venv / "bin" / "jpal", home)


def test_the_wheel_carries_every_module_and_data_file_of_the_source_tree(installed: Installed) -> None:
    names = set(zipfile.ZipFile(installed.wheel).namelist())
    mapped = {
        "app": "app",
        "templates": "app/templates",
        "static": "app/static",
        "locales": "app/locales",
        "migrations": "app/migrations",
    }
    expected = set()
    for folder, inside in mapped.items():
        for path in (PROJECT_ROOT / folder).rglob("*"):
            if path.is_file() and "__pycache__" not in path.parts:
                expected.add(f"{inside}/{path.relative_to(PROJECT_ROOT / folder).as_posix()}")
    assert expected - names == set()
    assert "app/migrations/alembic.ini" in names
    assert "app/locales/de/LC_MESSAGES/messages.po" in names
    # and nothing else: no module the sources no longer have (what a stale build/ would add)
    assert {name for name in names if ".dist-info/" not in name} - expected == set()


def test_the_installed_package_is_the_wheel_not_the_source_tree(installed: Installed) -> None:
    where = subprocess.run(
        [str(installed.python), "-c", "import app, app.resources as r; print(app.__file__); print(r.templates_dir())"],
        cwd=installed.home,
        env=installed.env(),
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    assert all(Path(path).is_relative_to(installed.python.parents[1]) for path in where), where


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_jpal_serves_and_a_bot_plays_a_session_from_the_wheel(installed: Installed) -> None:
    port = _free_port()
    base_url = f"http://127.0.0.1:{port}"
    log = (installed.home / "server.log").open("wb")
    server = subprocess.Popen(
        [str(installed.jpal), "serve", "--host", "127.0.0.1", "--port", str(port), "--demo"],
        cwd=installed.home,
        env=installed.env(JPAL_BASE_URL=base_url),
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    try:
        health = _wait_healthy(base_url, server, installed.home / "server.log")
        link = installed.run("link", "--algorithm", "jpal", "--seed", "3", JPAL_BASE_URL=base_url).strip()
        assert link.startswith(f"{base_url}/s/")
        page = httpx.get(link, timeout=30)  # a template of the wheel
        assert page.status_code == 200 and "participant.js" in page.text
        for script in re.findall(r'src="(/static/[^"]+\.js)"', page.text):  # the page's parts, in the wheel
            assert httpx.get(f"{base_url}{script}", timeout=30).status_code == 200, script
        played = json.loads(installed.run("bot", link, "--seed", "1"))
        assert played["status"] == "finished" and played["answers"] > 0
    finally:
        server.send_signal(signal.SIGTERM)
        server.wait(timeout=30)
    assert (installed.home / "data" / "jpal.sqlite3").is_file()  # a new SQLite file, where it was told
    version = installed.run("--version").strip()
    package = subprocess.run(
        [str(installed.python), "-c", "import importlib.metadata as m; print(m.version('jpal-ha-lab'))"],
        cwd=installed.home,
        env=installed.env(),
        capture_output=True,
        text=True,
        check=True,
    ).stdout.strip()
    assert version == f"jpal {package}"
    assert health["version"] == package == _project_version()
    assert re.search(rf"-{re.escape(package)}-", installed.wheel.name)


def test_export_works_from_any_directory(installed: Installed) -> None:
    out = installed.home / "export"
    printed = installed.run("export", "--out", str(out))
    assert "sessions.csv" in printed and (out / "codebook.csv").is_file()


def _wait_healthy(base_url: str, server: subprocess.Popen[bytes], log: Path) -> dict[str, str]:
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        if server.poll() is not None:
            raise AssertionError(f"jpal serve exited: {log.read_text()[-3000:]}")
        try:
            response = httpx.get(f"{base_url}/health", timeout=2)
            if response.status_code == 200:
                return dict(response.json())
        except httpx.HTTPError:
            pass
        time.sleep(0.2)
    raise AssertionError(f"jpal serve did not become healthy: {log.read_text()[-3000:]}")
