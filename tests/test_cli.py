import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.pinned_results import pinned_rows

PROJECT_ROOT = Path(__file__).resolve().parents[1]


def jpal(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("algorithm", ["parenting", "jpal", "jpal-ha", "q-learning"])
def test_simulate_smoke_json(algorithm, tmp_path):
    out = tmp_path / "trials.csv"
    result = jpal(
        "simulate", "--algorithm", algorithm, "--trials", "2", "--seed", "3", "--format", "json", "--out", str(out)
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report["algorithm"] == algorithm and report["trials"] == 2 and report["seed"] == 3
    for name in ("deaths", "btfqs", "recordings", "atfqs", "steps", "human_questions", "times_not_bothered"):
        assert set(report["metrics"][name]) == {"mean", "sd", "ci95", "n"}
    assert report["not_optimal"]["count"] + report["metrics"]["steps"]["n"] == 2
    rows = list(csv.DictReader(out.open()))
    assert [row["trial"] for row in rows] == ["0", "1"]
    assert {"deaths", "btfqs", "janew_deadly_pattern", "human_questions", "optimal_found"} <= set(rows[0])
    machine = report["machine"]  # whose bits these trials are
    assert set(machine) == {"vendor", "family", "capability", "torch", "blas", "onednn", "slug"}
    assert machine["capability"] and machine["slug"].count("_") == 5
    metadata = json.loads((tmp_path / "trials.csv.meta.json").read_text())
    assert metadata["machine"] == machine and metadata["trials_csv"] == "trials.csv"
    assert (metadata["seed"], metadata["trials"], metadata["algorithm"]) == (3, 2, algorithm)
    assert metadata["numerics"] == report["numerics"] == (None if algorithm == "q-learning" else "lean-ftz")
    assert metadata["app_version"]


def test_simulate_table_prints_table1_rows():
    result = jpal("simulate", "--algorithm", "jpal", "--setting", "relaxed", "--trials", "2", "--no-progress")
    assert result.returncode == 0, result.stderr
    for label in ("training deaths", "BTFQs", "recordings", "ATFQs", "overall steps", "human questions"):
        assert label in result.stdout
    assert "p_BTFQ 0.8" in result.stdout and "trials without the optimal policy: " in result.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--algorithm", "sarsa"], "'sarsa' is not one of"),
        (["--algorithm", "jpal", "--p-btfq", "1.5"], "--p-btfq"),
        (["--algorithm", "jpal", "--p-atfq", "-0.1"], "--p-atfq"),
        (["--algorithm", "jpal", "--trials", "0"], "--trials"),
        (["--algorithm", "jpal", "--setting", "wild"], "--setting"),
        (["--algorithm", "jpal", "--lockstep", "0"], "--lockstep"),
        (["--algorithm", "jpal", "--lockstep", "4", "--exact"], "--lockstep"),
        (["--algorithm", "jpal", "--lockstep", "4", "--numerics", "lean"], "--lockstep"),
        (["--algorithm", "jpal", "--numerics", "fastest"], "--numerics"),
        (["--algorithm", "jpal", "--numerics", "lean", "--exact"], "--numerics"),
        (["--algorithm", "q-learning", "--numerics", "lean"], "--numerics"),
        (["--algorithm", "q-learning", "--lockstep", "4"], "--lockstep"),
        (["--algorithm", "jpal", "--lockstep", "4", "--backend", "ray"], "--lockstep"),
        ([], "Missing option '--algorithm'"),
    ],
)
def test_bad_flags_exit_non_zero_with_one_line(args, message):
    result = jpal("simulate", *args)
    assert result.returncode != 0
    assert result.stderr.count("\n") == 1 and message in result.stderr and "Traceback" not in result.stderr


def test_simulate_exact_reproduces_the_stored_first_release_trials(tmp_path):
    """--exact: the first release's numerics, bit for bit as this machine signature's pins of
    results/table1/exact (as the core computes them where it has none: tests/core/test_convolution.py
    checks those statistics); the default numerics are reported as lean-ftz."""
    from app.core.algorithms import AgentConfig
    from app.core.numerics import EXACT
    from app.core.trial import run_trial

    pinned = pinned_rows("exact", "parenting")
    expected = (
        pinned[0] if pinned else run_trial(AgentConfig.for_algorithm("parenting"), 2024, 0, speedups=EXACT).as_row()
    )
    counters = ("deaths", "btfqs", "recordings", "atfqs", "steps", "answers", "memory_size")
    reports = {}
    for flag in ("--exact", None):
        out = tmp_path / f"{flag}.csv"
        args = ["simulate", "--algorithm", "parenting", "--trials", "1", "--seed", "2024", "--format", "json"]
        result = jpal(*args, "--out", str(out), *([flag] if flag else []))
        assert result.returncode == 0, result.stderr
        reports[flag] = json.loads(result.stdout)
        row = next(csv.DictReader(out.open()))
        if flag:
            assert {c: row[c] for c in counters} == {c: str(expected[c]) for c in counters}
    assert reports["--exact"]["numerics"] == "exact" and reports[None]["numerics"] == "lean-ftz"


def test_every_default_numerics_is_the_cores_default():
    """The modules that spell the default out (so that importing them loads no torch) agree with
    app.core.numerics.DEFAULT_NUMERICS: a simulation, a sweep, a dashboard run, the notebook API,
    a new participant session."""
    import inspect

    from app import api
    from app.core.numerics import DEFAULT_NUMERICS, NUMERICS
    from app.services.participant.creation import SESSION_NUMERICS
    from app.services.simulation.batches import SimulationPlan
    from app.services.simulation.runs import RunRequest
    from app.services.simulation.sweep import run_sweep

    assert DEFAULT_NUMERICS in NUMERICS and SESSION_NUMERICS == DEFAULT_NUMERICS
    assert SimulationPlan(agent=None, trials=1, seed=0).numerics == DEFAULT_NUMERICS
    assert RunRequest(algorithm="jpal", setting="conservative", trials=1, seed=0).numerics == DEFAULT_NUMERICS
    for function in (run_sweep, api.run_trials):
        assert inspect.signature(function).parameters["numerics"].default == DEFAULT_NUMERICS


def test_simulate_names_the_lean_numerics_and_runs_its_trials(tmp_path):
    """--numerics lean: the report names it, and the CSV holds the trials the core computes with it."""
    from app.cli.simulations import NumericsChoice
    from app.core.algorithms import AgentConfig
    from app.core.numerics import LEAN, NUMERICS
    from app.core.trial import run_trial

    assert [choice.value for choice in NumericsChoice] == list(NUMERICS)  # the flag's list is the core's
    out = tmp_path / "trials.csv"
    args = ["simulate", "--algorithm", "jpal", "--trials", "1", "--seed", "6", "--format", "json", "--no-progress"]
    result = jpal(*args, "--numerics", "lean", "--out", str(out))
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["numerics"] == "lean"
    expected = run_trial(AgentConfig.for_algorithm("jpal"), 6, 0, speedups=LEAN).as_row()
    row = next(csv.DictReader(out.open()))
    assert {c: row[c] for c in ("steps", "btfqs", "answers")} == {
        c: str(expected[c]) for c in ("steps", "btfqs", "answers")
    }


def test_simulate_lockstep_runs_the_batched_numerics(tmp_path):
    """--lockstep K: the report and CSV name the batched numerics, and the trials are the ones
    the core's lockstep computes (K does not change them)."""
    from app.core.algorithms import AgentConfig
    from app.core.lockstep import run_lockstep_trials

    out = tmp_path / "trials.csv"
    args = ["simulate", "--algorithm", "jpal-ha", "--trials", "2", "--seed", "4", "--format", "json"]
    result = jpal(*args, "--lockstep", "2", "--out", str(out), "--no-progress")
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["numerics"] == "batched"
    rows = list(csv.DictReader(out.open()))
    expected = sorted(run_lockstep_trials(AgentConfig.for_algorithm("jpal-ha"), 4, range(2), 1), key=lambda r: r.index)
    assert [row["steps"] for row in rows] == [str(r.counters.steps) for r in expected]
