"""The layout docs name only what exists: every repository path (``app/web/schemas.py``,
``scripts/``, ``static/*.js``) and every dotted module name (``app.services.studies.seeds``, or a name in a
module: ``app.core.agent.Agent``) that docs/architecture.md, README.md and CONTRIBUTING.md mention,
in prose, backticks, links or the layout blocks alike. A rename or a move that leaves them behind
fails here instead of misleading the next reader."""

from __future__ import annotations

import ast
import re
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CHECKED_DOCS = ("docs/architecture.md", "README.md", "CONTRIBUTING.md")

# A path starts at one of the repository's top folders, not inside a URL or another path (no
# letter, digit, dot, slash or dash before it), and runs over path characters; a trailing dot or
# comma is the sentence's.
TOP_FOLDERS = (
    "app",
    "docs",
    "scripts",
    "benchmarks",
    "tests",
    "migrations",
    "static",
    "templates",
    "locales",
    "results",
)
PATH = re.compile(rf"(?<![\w./\-])(?:{'|'.join(TOP_FOLDERS)})/[\w./*\-]*")
MODULE = re.compile(r"(?<![\w./\-])app(?:\.[A-Za-z_]\w*)+")
FILE_SUFFIXES = {"py", "md", "js", "css", "html", "toml", "json", "sh", "yaml", "txt", "csv"}  # app.py is a file
# An all-capitals segment stands for any name: locales/LANG/LC_MESSAGES/messages.po.
PLACEHOLDER = re.compile(r"^[A-Z][A-Z_]*$")


def mentioned_paths(text: str) -> set[str]:
    return {match.rstrip(".,") for match in PATH.findall(text)}


def mentioned_modules(text: str) -> set[str]:
    return {match for match in MODULE.findall(text) if match.rsplit(".", 1)[1] not in FILE_SUFFIXES}


def path_exists(root: Path, mention: str) -> bool:
    pattern = "/".join("*" if PLACEHOLDER.match(part) else part for part in mention.rstrip("/").split("/"))
    if "*" in pattern:
        return any(root.glob(pattern))
    return (root / pattern).exists()


@cache
def _names_defined_in(source: Path) -> frozenset[str]:
    tree = ast.parse(source.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            names.update(target.id for target in targets if isinstance(target, ast.Name))
        elif isinstance(node, ast.ImportFrom | ast.Import):
            names.update((alias.asname or alias.name).split(".")[0] for alias in node.names)
    return frozenset(names)


def _module_file(root: Path, parts: list[str]) -> Path | None:
    folder = root.joinpath(*parts)
    for candidate in (folder.with_suffix(".py"), folder / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def module_exists(root: Path, dotted: str) -> bool:
    """``app.x.y`` is a module or package under ``root``, or ``app.x.y.name`` a name it defines
    (a function, class, assignment or import at its top level)."""
    parts = dotted.split(".")
    if _module_file(root, parts) is not None:
        return True
    source = _module_file(root, parts[:-1])
    return source is not None and parts[-1] in _names_defined_in(source)


def missing_mentions(root: Path, text: str) -> list[str]:
    missing = [path for path in mentioned_paths(text) if not path_exists(root, path)]
    missing += [module for module in mentioned_modules(text) if not module_exists(root, module)]
    return sorted(missing)


@pytest.mark.parametrize("doc", CHECKED_DOCS)
def test_every_path_and_module_the_doc_names_exists(doc: str) -> None:
    text = (ROOT / doc).read_text(encoding="utf-8")
    assert mentioned_paths(text), f"{doc} names no path: the extraction is broken"
    assert missing_mentions(ROOT, text) == []


def test_a_stale_path_or_module_is_reported_and_present_ones_are_not(tmp_path: Path) -> None:
    (tmp_path / "app" / "cli").mkdir(parents=True)
    (tmp_path / "app" / "cli" / "__init__.py").write_text("def main() -> None: ...\nLIMIT = 3\n")
    (tmp_path / "static").mkdir()
    (tmp_path / "static" / "grid.js").write_text("")
    text = (
        "See `app/cli.py` and [the cli](app/cli/), static/*.js and static/*.css, locales/LANG/x.po,"
        " app.cli, app.cli.main, app.cli.LIMIT, app.cli.gone, (app.py) and https://example.org/app/nothing."
    )
    assert missing_mentions(tmp_path, text) == [
        "app.cli.gone",
        "app/cli.py",
        "locales/LANG/x.po",
        "static/*.css",
    ]
