"""No file of the repository refers to a path outside it.

Everything a reader or the code needs (the algorithm's description included, docs/algorithm.md)
lives in the repository, so a fresh clone is complete. A relative path that climbs (``../``) is
resolved against the directory of the file that contains it and must land on a tracked file or
directory; an absolute path to a folder beside this checkout is refused outright.
"""

from __future__ import annotations

import posixpath
import re
import subprocess
from collections.abc import Iterable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# One or more "../" and the path-like characters after them; not the tail of a longer run of dots.
CLIMBING_PATH = re.compile(r"(?<![\w.])(?:\.\./)+[\w.\-/]*")


def climbing_paths(text: str) -> list[str]:
    """Every ``../`` path written in ``text``, without a sentence's trailing punctuation."""
    found = []
    for match in CLIMBING_PATH.finditer(text):
        path = match.group(0).rstrip(",;:")
        if path.endswith(".") and not path.endswith(".."):
            path = path[:-1]
        found.append(path)
    return found


def repository_entries(files: Iterable[str]) -> set[str]:
    """The tracked files and every directory above them, as repository-relative POSIX paths."""
    entries = {"."}
    for name in files:
        entries.add(name)
        parent = posixpath.dirname(name)
        while parent:
            entries.add(parent)
            parent = posixpath.dirname(parent)
    return entries


def outside_references(name: str, text: str, entries: set[str]) -> list[str]:
    """The ``../`` paths of file ``name`` that leave the repository or name nothing in it."""
    bad = []
    for path in climbing_paths(text):
        target = posixpath.normpath(posixpath.join(posixpath.dirname(name), path))
        if target == ".." or target.startswith("../"):
            bad.append(f"{name}: {path} leaves the repository")
        elif target not in entries:
            bad.append(f"{name}: {path} resolves to {target}, which is not in the repository")
    return bad


def tracked_files() -> list[str]:
    try:
        listing = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True, timeout=60)
    except (OSError, subprocess.CalledProcessError) as error:
        pytest.skip(f"not a git checkout ({error})")
    return [name for name in listing.stdout.decode().split("\0") if name]


def text_of(name: str) -> str | None:
    """The file's text, or None for a binary (or deleted but still tracked) file."""
    try:
        data = (ROOT / name).read_bytes()
    except OSError:
        return None
    if b"\0" in data:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


# What stands beside this checkout (e.g. a shared/ folder of the workplace), as absolute paths: a
# file naming one of them points outside the repository. Only what really exists counts, so that
# an example path in the docs (/tmp/sock) is not mistaken for one when the checkout is in /tmp.
SIBLINGS = (
    []
    if ROOT.parent == ROOT.parent.parent
    else [f"{entry.as_posix()}/" for entry in ROOT.parent.iterdir() if entry != ROOT and entry.is_dir()]
)


@pytest.mark.subprocess
def test_no_tracked_file_refers_to_a_path_outside_the_repository():
    files = tracked_files()
    entries = repository_entries(files)
    problems = []
    for name in files:
        text = text_of(name)
        if text is None:
            continue
        problems += outside_references(name, text, entries)
        inside_removed = text.replace(f"{ROOT.as_posix()}/", "")
        problems += [
            f"{name}: names the absolute path {path}, outside the repository"
            for path in SIBLINGS
            if path in inside_removed
        ]
    assert len(files) > 50  # the listing really is the repository's
    assert not problems, "\n".join(problems)


UP = ".." + "/"  # spelled in two pieces so that this file itself climbs nowhere
ENTRIES = repository_entries(["README.md", "docs/algorithm.md", "app/core/agent.py", "results/table1/run.sh"])


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("README.md", "the specification is `" + UP + "shared/spec/algorithm.md`."),
        ("app/core/agent.py", "# see " + UP * 2 + "shared/spec/algorithm.md section 5"),
        ("docs/algorithm.md", "[spec](" + UP * 2 + "elsewhere.md)"),
        ("results/table1/run.sh", "cd " + UP * 3 + " && ls"),
        ("docs/algorithm.md", "[gone](" + UP + "NOTES.md)"),
    ],
)
def test_a_path_that_leaves_the_repository_or_names_nothing_in_it_is_reported(name, text):
    assert len(outside_references(name, text, ENTRIES)) == 1


@pytest.mark.parametrize(
    ("name", "text"),
    [
        ("docs/algorithm.md", "See the [README](" + UP + "README.md#two-commands)."),
        ("results/table1/run.sh", "JPAL=${JPAL:-$(cd " + UP + ".. && pwd)/.venv/bin/jpal}"),
        ("docs/algorithm.md", "back to " + UP + "app/core/agent.py, and the path /..., and a..../b"),
        ("README.md", "no climbing here: docs/algorithm.md §5.2, https://example.org/a/b"),
    ],
)
def test_a_path_that_stays_inside_the_repository_is_accepted(name, text):
    assert outside_references(name, text, ENTRIES) == []
