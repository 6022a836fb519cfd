"""The layers and the services' packages import only in their allowed directions.

Read from the source (``ast``), so a function-level import counts as much as a top-level one;
an import under ``if TYPE_CHECKING:`` is left out, because it never runs (an annotation names a
type of another package without depending on it at run time).
"""

from __future__ import annotations

import ast
import importlib
from functools import cache
from graphlib import CycleError, TopologicalSorter
from pathlib import Path

import pytest

APP = Path(__file__).resolve().parents[1] / "app"
SERVICES = APP / "services"

# Which services packages each may import (``participant.protocol`` is part of ``participant``).
ALLOWED: dict[str, set[str]] = {
    "operations": set(),
    "accounts": set(),
    "participant": {"operations"},
    "robot": {"participant"},
    "data": {"participant"},
    "simulation": {"participant", "operations"},
    "planning": {"participant", "simulation", "analysis"},
    "studies": {"participant", "data", "robot", "operations"},
    "analysis": {"participant", "data", "robot", "simulation"},
}

# What each layer must not import (app.core: the algorithm, pure).
FORBIDDEN: dict[str, tuple[str, ...]] = {
    "core": ("app.db", "app.services", "app.web", "app.cli", "sqlalchemy", "fastapi", "starlette", "jinja2"),
    "db": ("app.services", "app.web", "app.cli", "fastapi", "starlette", "jinja2"),
    "services": ("app.web", "app.cli", "fastapi", "starlette", "jinja2"),
}


def python_files(root: Path) -> list[Path]:
    return sorted(path for path in root.rglob("*.py") if "__pycache__" not in path.parts)


@cache
def imports_of(path: Path) -> tuple[str, ...]:
    """The absolute modules ``path`` imports at run time."""
    tree = ast.parse(path.read_text())
    annotations_only = {
        id(inner)
        for node in ast.walk(tree)
        if isinstance(node, ast.If) and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING"
        for inner in ast.walk(node)
    }
    found: list[str] = []
    for node in ast.walk(tree):
        if id(node) in annotations_only:
            continue
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append(node.module)
            found.extend(f"{node.module}.{alias.name}" for alias in node.names)
        elif isinstance(node, ast.Import):
            found.extend(alias.name for alias in node.names)
    return tuple(found)


def package_of(module: str) -> str | None:
    """The services package of ``app.services.X...`` (None for other modules, and for what
    ``app.services`` itself defines: ``lazy_exports``)."""
    parts = module.split(".")
    if parts[:2] != ["app", "services"] or len(parts) < 3 or parts[2] not in packages():
        return None
    return parts[2]


@cache
def packages() -> list[str]:
    return sorted(path.name for path in SERVICES.iterdir() if (path / "__init__.py").exists())


def test_the_allowed_directions_have_no_circle_and_name_every_package():
    try:
        order = list(TopologicalSorter(ALLOWED).static_order())
    except CycleError as circle:  # pragma: no cover - what the test is for
        pytest.fail(f"the allowed directions go round in a circle: {circle.args[1]}")
    assert sorted(order) == packages()


def test_services_hold_packages_only():
    modules = sorted(path.name for path in SERVICES.glob("*.py"))
    assert modules == ["__init__.py"], "a services module belongs in the package of its domain"


@pytest.mark.parametrize("package", packages())
def test_a_package_imports_only_the_packages_it_may(package):
    wrong = sorted(
        f"{path.relative_to(APP.parent)} imports {module}"
        for path in python_files(SERVICES / package)
        for module in imports_of(path)
        if (other := package_of(module)) not in (None, package) and other not in ALLOWED[package]
    )
    assert not wrong, "\n".join(wrong)


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_a_layer_imports_nothing_above_it(layer):
    wrong = sorted(
        f"{path.relative_to(APP.parent)} imports {module}"
        for path in python_files(APP / layer)
        for module in imports_of(path)
        if module.startswith(FORBIDDEN[layer])
    )
    assert not wrong, "\n".join(wrong)


def test_the_web_and_the_cli_import_services_from_package_names():
    package_paths = {".".join(path.relative_to(APP.parent).parts[:-1]) for path in SERVICES.rglob("__init__.py")} - {
        "app.services"
    }
    deep = sorted(
        f"{path.relative_to(APP.parent)}: {node.module}"
        for layer in ("web", "cli")
        for path in python_files(APP / layer)
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.ImportFrom)
        and (node.module or "").startswith("app.services.")
        and node.module not in package_paths
    )
    assert not deep, "import these from their package's name:\n" + "\n".join(deep)


@pytest.mark.parametrize("package", [*packages(), "participant.protocol"])
def test_a_package_says_its_job_and_exports_names_that_exist(package):
    module = importlib.import_module(f"app.services.{package}")
    assert module.__doc__ and len(module.__doc__.split()) > 10, "its docstring says its job"
    missing = [name for name in getattr(module, "__all__", ()) if not hasattr(module, name)]
    assert not missing
