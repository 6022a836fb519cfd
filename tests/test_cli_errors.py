"""Invalid input to every ``jpal`` command exits non-zero with one ``jpal: error: ...`` line on
stderr and no traceback. The invocations run as real subprocesses, a few at a time."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor

import pytest

from tests.databases import DataDir, fresh_data_dir

UNREACHABLE = "http://127.0.0.1:1/s/" + "A" * 32

# name -> (arguments, stdin); {dir} and {file} are filled in with paths in the data directory
CASES: dict[str, tuple[list[str], str]] = {
    "simulate-bad-algorithm": (["simulate", "--algorithm", "sarsa"], ""),
    "simulate-p-out-of-range": (["simulate", "--algorithm", "jpal", "--p-btfq", "1.5"], ""),
    "simulate-zero-trials": (["simulate", "--algorithm", "jpal", "--trials", "0"], ""),
    "simulate-negative-seed": (["simulate", "--algorithm", "jpal", "--seed", "-1"], ""),
    "simulate-exact-q-learning": (["simulate", "--algorithm", "q-learning", "--exact", "--trials", "1"], ""),
    "simulate-huge-seed": (["simulate", "--algorithm", "jpal", "--seed", str(2**64)], ""),
    "link-bad-algorithm": (["link", "--algorithm", "q-learning"], ""),
    "link-bad-setting": (["link", "--setting", "reckless"], ""),
    "link-bad-answer-check": (["link", "--answer-check", "never"], ""),
    "link-seed-too-big": (["link", "--seed", str(2**63)], ""),
    "link-study-name-too-long": (["link", "--study", "s" * 201], ""),
    "link-study-name-blank": (["link", "--study", " "], ""),
    "link-unknown-language": (["link", "--language", "xx"], ""),
    "link-entry-with-robot": (["link", "--entry", "--robot"], ""),
    "seeds-one-candidate": (["seeds", "--candidates", "1"], ""),
    "seeds-top-beyond-candidates": (["seeds", "--candidates", "3", "--top", "4"], ""),
    "seeds-bad-algorithm": (["seeds", "--algorithm", "q-learning"], ""),
    "link-protocol-not-json": (["link", "--protocol", "{file}"], ""),
    "link-protocol-bad-item": (["link", "--protocol", "{protocol}"], ""),
    "link-protocol-missing": (["link", "--protocol", "{dir}"], ""),
    "bot-not-a-url": (["bot", "not a url"], ""),
    "bot-unreachable": (["bot", UNREACHABLE], ""),
    "export-unknown-study": (["export", "--study", "999", "--out", "{dir}"], ""),
    "export-out-is-a-file": (["export", "--out", "{file}"], ""),
    "replay-unknown-session": (["replay", "999"], ""),
    "replay-session-id-too-big": (["replay", str(2**31)], ""),  # beyond a 32-bit id (PostgreSQL's INTEGER)
    "export-study-id-too-big": (["export", "--study", str(2**31), "--out", "{dir}"], ""),
    "export-fast-ms-negative": (["export", "--out", "{dir}", "--fast-ms", "-1"], ""),
    "export-agreement-above-one": (["export", "--out", "{dir}", "--min-agreement", "1.5"], ""),
    "export-parquet-without-out": (["export", "--preferences", "{dir}.jsonl", "--format", "parquet"], ""),
    "export-bad-format": (["export", "--out", "{dir}", "--format", "xlsx"], ""),
    "analyse-no-runs": (["analyse"], ""),
    "analyse-not-a-run-id": (["analyse", "--runs", "1,x"], ""),
    "analyse-unknown-run": (["analyse", "--runs", "999"], ""),
    "analyse-bad-grouping": (["analyse", "--runs", "1", "--by", "mood"], ""),
    "create-user-duplicate": (["admin", "create-user", "alice", "--password-stdin"], "another password\n"),
    "create-user-short-password": (["admin", "create-user", "bob", "--password-stdin"], "short\n"),
    "serve-port-0": (["serve", "--port", "0"], ""),
    "serve-port-70000": (["serve", "--port", "70000"], ""),
    "serve-no-workers": (["serve", "--workers", "0"], ""),
    "serve-too-many-workers": (["serve", "--workers", "17"], ""),
    "serve-workers-not-a-number": (["serve", "--workers", "two"], ""),
    "robot-not-a-websocket-url": (["robot", "http://127.0.0.1:1/api/robot"], ""),
    "robot-without-a-key": (["robot", "ws://127.0.0.1:1/api/robot"], ""),  # JPAL_* are not passed on
    "robot-bad-driver": (["robot", "ws://127.0.0.1:1/api/robot", "--driver", "roomba"], ""),
    "robot-negative-done": (["robot", "ws://127.0.0.1:1/api/robot", "--done", "-1"], ""),
}


@pytest.fixture(scope="module")
def results(tmp_path_factory, fresh_database) -> Iterator[dict[str, subprocess.CompletedProcess]]:
    with fresh_data_dir(tmp_path_factory.mktemp("jpal-data")) as data_dir:
        created = data_dir.jpal("admin", "create-user", "alice", "--password-stdin", stdin="a good password\n")
        assert created.returncode == 0, created.stderr  # also migrates the database once, before the rest
        a_file = data_dir.path / "not-a-directory"
        a_file.write_text("x", encoding="utf-8")
        bad_protocol = data_dir.path / "protocol.json"
        bad_protocol.write_text('{"questionnaire": [{"type": "likert", "id": "x"}]}', encoding="utf-8")
        paths = {"{dir}": str(data_dir.path / "export"), "{file}": str(a_file), "{protocol}": str(bad_protocol)}

        def run(case: tuple[list[str], str]) -> subprocess.CompletedProcess:
            args, stdin = case
            return data_dir.jpal(*[paths.get(arg, arg) for arg in args], stdin=stdin)

        with ThreadPoolExecutor(max_workers=4) as pool:
            yield dict(zip(CASES, pool.map(run, CASES.values()), strict=True))


@pytest.mark.parametrize("name", list(CASES))
def test_bad_input_exits_non_zero_with_one_error_line(results, name):
    result = results[name]
    lines = result.stderr.splitlines()
    assert result.returncode != 0, (result.stdout, result.stderr)
    assert "Traceback" not in result.stderr
    assert len(lines) == 1 and lines[0].startswith("jpal: error: "), result.stderr
    assert len(lines[0]) > len("jpal: error: ") + 5  # a reason, not just the prefix


@pytest.mark.parametrize(
    "url",
    [
        "postgresql+psycopg://nobody@/nothing?host=/nonexistent-socket-dir",  # no server there
        "not a database url",
        "mysql+nosuchdriver://x@localhost/db",  # a driver that is not installed
    ],
)
def test_a_database_that_cannot_be_used_is_one_error_line(tmp_path, url):
    env = {**DataDir(tmp_path, f"sqlite:///{tmp_path / 'jpal.sqlite3'}").env(), "JPAL_DATABASE_URL": url}
    result = subprocess.run(
        [sys.executable, "-m", "app.cli", "link"], capture_output=True, text=True, env=env, timeout=120
    )
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert result.stderr.count("\n") == 1 and result.stderr.startswith("jpal: error: "), result.stderr
    assert "database" in result.stderr


def test_parquet_without_pyarrow_is_one_error_line_and_writes_nothing(tmp_path, data_dir_database):
    hidden = tmp_path / "no-pyarrow"
    (hidden / "pyarrow").mkdir(parents=True)
    (hidden / "pyarrow" / "__init__.py").write_text("raise ImportError('not installed here')\n", encoding="utf-8")
    data_dir = DataDir(tmp_path, data_dir_database)
    env = data_dir.env(PYTHONPATH=str(hidden))  # this `pyarrow` shadows the installed one
    out = tmp_path / "tables"
    result = subprocess.run(
        [sys.executable, "-m", "app.cli", "export", "--out", str(out), "--format", "parquet"],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert result.stderr.startswith("jpal: error: ") and result.stderr.count("\n") == 1, result.stderr
    assert "pip install 'jpal-ha-lab[parquet]'" in result.stderr and not out.exists()
