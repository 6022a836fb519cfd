"""Invalid input to every ``jpal`` command exits non-zero with one ``jpal: error: ...`` line on
stderr and no traceback. The invocations run as real subprocesses, a few at a time."""

from __future__ import annotations

import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

UNREACHABLE = "http://127.0.0.1:1/s/" + "A" * 32

# name -> (arguments, stdin); {dir} and {file} are filled in with paths in the data directory
CASES: dict[str, tuple[list[str], str]] = {
    "simulate-bad-algorithm": (["simulate", "--algorithm", "sarsa"], ""),
    "simulate-p-out-of-range": (["simulate", "--algorithm", "jpal", "--p-btfq", "1.5"], ""),
    "simulate-zero-trials": (["simulate", "--algorithm", "jpal", "--trials", "0"], ""),
    "simulate-negative-seed": (["simulate", "--algorithm", "jpal", "--seed", "-1"], ""),
    "simulate-huge-seed": (["simulate", "--algorithm", "jpal", "--seed", str(2**64)], ""),
    "link-bad-algorithm": (["link", "--algorithm", "q-learning"], ""),
    "link-bad-setting": (["link", "--setting", "reckless"], ""),
    "link-bad-answer-check": (["link", "--answer-check", "never"], ""),
    "link-seed-too-big": (["link", "--seed", str(2**63)], ""),
    "bot-not-a-url": (["bot", "not a url"], ""),
    "bot-unreachable": (["bot", UNREACHABLE], ""),
    "export-unknown-study": (["export", "--study", "999", "--out", "{dir}"], ""),
    "export-out-is-a-file": (["export", "--out", "{file}"], ""),
    "replay-unknown-session": (["replay", "999"], ""),
    "create-user-duplicate": (["admin", "create-user", "alice", "--password-stdin"], "another password\n"),
    "create-user-short-password": (["admin", "create-user", "bob", "--password-stdin"], "short\n"),
    "serve-port-0": (["serve", "--port", "0"], ""),
    "serve-port-70000": (["serve", "--port", "70000"], ""),
    "serve-no-workers": (["serve", "--workers", "0"], ""),
    "serve-too-many-workers": (["serve", "--workers", "17"], ""),
    "serve-workers-not-a-number": (["serve", "--workers", "two"], ""),
}


def jpal(data_dir: Path, args: list[str], stdin: str = "") -> subprocess.CompletedProcess:
    env = {**os.environ, "JPAL_DATA_DIR": str(data_dir)}
    env.pop("JPAL_DATABASE_URL", None)
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *args], input=stdin, capture_output=True, text=True, env=env, timeout=120
    )


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> dict[str, subprocess.CompletedProcess]:
    data_dir = tmp_path_factory.mktemp("jpal-data")
    created = jpal(data_dir, ["admin", "create-user", "alice", "--password-stdin"], "a good password\n")
    assert created.returncode == 0, created.stderr  # also migrates the database once, before the rest
    a_file = data_dir / "not-a-directory"
    a_file.write_text("x", encoding="utf-8")
    paths = {"{dir}": str(data_dir / "export"), "{file}": str(a_file)}

    def run(case: tuple[list[str], str]) -> subprocess.CompletedProcess:
        args, stdin = case
        return jpal(data_dir, [paths.get(arg, arg) for arg in args], stdin)

    with ThreadPoolExecutor(max_workers=4) as pool:
        return dict(zip(CASES, pool.map(run, CASES.values()), strict=True))


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input_exits_non_zero_with_one_error_line(results, name):
    result = results[name]
    lines = result.stderr.splitlines()
    assert result.returncode != 0, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    assert len(lines) == 1 and lines[0].startswith("jpal: error: "), result.stderr
    assert len(lines[0]) > len("jpal: error: ") + 5  # a reason, not just the prefix
