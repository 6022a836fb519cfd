"""`jpal analyse --runs` gives the run comparison page's numbers, and `jpal simulate --save
--format json` the same numbers for the run it stored."""

from __future__ import annotations

import csv
import io
import json
import math
import subprocess
import sys

from fastapi.testclient import TestClient

from app.config import Settings
from app.db.engine import make_engine, make_session_factory
from app.db.migrate import upgrade_to_head
from app.services.participant import SessionManager
from tests.databases import PROJECT_ROOT, jpal_env
from tests.web.login_helpers import log_in_as
from tests.web.test_analysis import stored_fake_run


def jpal(env: dict[str, str], *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=300, env=env, cwd=PROJECT_ROOT
    )


def same_cell(text: str, value: object) -> bool:
    """A CSV cell of the page's download and the JSON value of the CLI hold the same number."""
    if text == "":
        return value is None or (isinstance(value, float) and math.isnan(value))
    if isinstance(value, bool):
        return text == ("true" if value else "false")
    if isinstance(value, int | float):
        return float(text) == float(value)
    return text == str(value)


def test_the_cli_gives_the_analysis_pages_numbers_for_the_same_runs(tmp_path, data_dir_database):
    upgrade_to_head(data_dir_database)
    engine = make_engine(data_dir_database)
    manager = SessionManager(make_session_factory(engine))
    runs = [  # five or more optimal trials per group: enough for the bootstrap intervals
        stored_fake_run(manager, "parenting", [1, 2, 3, 5, 4]),
        stored_fake_run(manager, "jpal", [4, 5, 6, 2, 7, 5]),
        stored_fake_run(manager, "jpal-ha", [7, 8, 9, 3, 6, 100], optimal=[True] * 5 + [False]),
    ]
    ids = ",".join(map(str, runs))
    with TestClient(create_app(tmp_path, manager)) as client:
        log_in_as(client)
        page = {
            name: list(
                csv.DictReader(io.StringIO(client.get(f"/dashboard/analysis/tables/{name}.csv?runs={ids}").text))
            )
            for name in ("summary", "kruskal", "dunn")
        }
    engine.dispose()
    result = jpal(jpal_env(tmp_path, data_dir_database), "analyse", "--runs", ids, "--json")
    assert result.returncode == 0, result.stderr
    cli = json.loads(result.stdout)
    assert [run["id"] for run in cli["runs"]] == runs and cli["not_optimal"] == {
        "parenting": 0,
        "jpal": 0,
        "jpal-ha": 1,
    }
    for name, rows in page.items():
        assert len(rows) == len(cli["tables"][name]) > 0, name
        for page_row, cli_row in zip(rows, cli["tables"][name], strict=True):
            assert page_row.keys() == cli_row.keys()
            assert all(same_cell(page_row[k], cli_row[k]) for k in page_row), (name, page_row, cli_row)
    # the bootstrap intervals are there, and the same on both sides (checked above)
    assert any(row["cliffs_delta_ci95_low"] is not None for row in cli["tables"]["dunn"])
    text = jpal(jpal_env(tmp_path, data_dir_database), "analyse", "--runs", ids)
    assert text.returncode == 0 and "Kruskal-Wallis" in text.stdout and "cliffs_delta_ci95_low" in text.stdout


def create_app(tmp_path, manager):
    from app.web.app import create_app as make

    return make(Settings(data_dir=tmp_path, base_url="http://testserver"), manager)


def test_simulate_json_of_a_stored_run_carries_what_analyse_gives(tmp_path, data_dir_database):
    env = jpal_env(tmp_path, data_dir_database)
    args = ("--trials", "3", "--seed", "2", "--save", "--format", "json", "--no-progress")
    simulated = jpal(env, "simulate", "--algorithm", "q-learning", *args)
    assert simulated.returncode == 0, simulated.stderr
    report = json.loads(simulated.stdout)
    analysed = jpal(env, "analyse", "--runs", str(report["run_id"]), "--format", "json")
    assert analysed.returncode == 0, analysed.stderr
    assert report["analysis"] == json.loads(analysed.stdout)
    summary = {row["metric"]: row for row in report["analysis"]["tables"]["summary"]}
    assert summary["steps"]["mean"] == report["metrics"]["steps"]["mean"]
