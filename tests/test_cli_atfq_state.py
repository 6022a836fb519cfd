"""``--atfq-state`` of ``jpal simulate`` and ``jpal sweep``: passed to the agent, reported, stored
with a saved run (whose replay plan uses it), refused with one line when it cannot apply."""

import csv
import json
import subprocess
import sys

import pytest

from app.db.engine import make_engine, make_session_factory
from app.db.models import SimulationRun
from app.services.simulation import runs as simulation_runs
from tests.databases import jpal_env

RELAXED_JPAL_HA = ["--algorithm", "jpal-ha", "--setting", "relaxed", "--trials", "3", "--seed", "11"]


def jpal(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    command = [sys.executable, "-m", "app.cli", *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=300, env=env)


def simulate(tmp_path, *flags: str) -> tuple[dict, list[dict[str, str]]]:
    out = tmp_path / f"trials{'-'.join(flags)}.csv"
    result = jpal("simulate", *RELAXED_JPAL_HA, *flags, "--format", "json", "--no-progress", "--out", str(out))
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout), list(csv.DictReader(out.open()))


def counters(rows: list[dict[str, str]]) -> list[dict[str, str]]:
    return [{k: v for k, v in row.items() if k != "seconds"} for row in rows]


def test_simulate_reports_the_mode_and_recorded_is_the_default(tmp_path):
    default, default_rows = simulate(tmp_path)
    recorded, recorded_rows = simulate(tmp_path, "--atfq-state", "recorded")
    current, current_rows = simulate(tmp_path, "--atfq-state", "current")
    assert (default["atfq_state"], recorded["atfq_state"], current["atfq_state"]) == ("recorded", "recorded", "current")
    assert counters(default_rows) == counters(recorded_rows)
    assert counters(current_rows) != counters(recorded_rows)


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["simulate", "--algorithm", "jpal", "--atfq-state", "later"], "--atfq-state"),
        (["simulate", "--algorithm", "q-learning", "--atfq-state", "current"], "Q-learning asks nothing"),
        (["sweep", "--algorithm", "jpal", "--out", "x", "--atfq-state", "now"], "--atfq-state"),
    ],
)
def test_a_bad_atfq_state_is_one_error_line(args, message):
    result = jpal(*args)
    assert result.returncode != 0
    assert result.stderr.count("\n") == 1 and message in result.stderr and "Traceback" not in result.stderr


def test_a_saved_run_stores_the_mode_and_replays_with_it(tmp_path, data_dir_database):
    args = ["simulate", *RELAXED_JPAL_HA, "--atfq-state", "current", "--save", "--format", "json", "--no-progress"]
    result = jpal(*args, env=jpal_env(tmp_path, data_dir_database))
    assert result.returncode == 0, result.stderr
    run_id = json.loads(result.stdout)["run_id"]
    engine = make_engine(data_dir_database)
    try:
        with make_session_factory(engine)() as db:
            run = db.get(SimulationRun, run_id)
            assert run.atfq_state == "current"
            assert simulation_runs.plan_of(run).agent.atfq_state.value == "current"
    finally:
        engine.dispose()


def test_sweep_names_current_mode_files_and_reports_the_mode(tmp_path):
    out = tmp_path / "sweep"
    args = ["sweep", "--algorithm", "jpal", "--p-btfq", "0.8", "--trials", "1", "--out", str(out), "--no-progress"]
    result = jpal(*args, "--atfq-state", "current")
    assert result.returncode == 0, result.stderr
    assert (out / "jpal_btfq0.8_rec0.8_atfq0.8_current.csv").exists()
    assert [row["atfq_state"] for row in csv.DictReader((out / "summary.csv").open())] == ["current"]
