"""The package's data directories (templates, static files, message catalogues, migrations) at run time.

They live at the top of the source tree; pyproject.toml maps them into the package as
``app.templates``, ``app.static``, ``app.locales`` and ``app.migrations``, so the same lookup through
importlib.resources finds them in a wheel install, an editable install and a container alike.
"""

from __future__ import annotations

from importlib import metadata, resources
from pathlib import Path

DISTRIBUTION = "jpal-ha-lab"


def data_dir(package: str) -> Path:
    """The directory of one of the mapped data packages (``"app.templates"``, ...). Wheels are
    installed unpacked, so this is a real directory that Jinja, Starlette and Alembic can read."""
    found = resources.files(package)
    if not isinstance(found, Path):  # a zip import: none of our installs, but say so clearly
        raise RuntimeError(f"{package} is not a directory on disk ({found!r}); install the wheel unpacked")
    return found


def templates_dir() -> Path:
    return data_dir("app.templates")


def static_dir() -> Path:
    return data_dir("app.static")


def locales_dir() -> Path:
    return data_dir("app.locales")


def migrations_dir() -> Path:
    return data_dir("app.migrations")


def version() -> str:
    """The installed distribution's version: what ``jpal --version`` and ``/health`` report."""
    return metadata.version(DISTRIBUTION)
