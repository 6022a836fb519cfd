"""`jpal sweep`: the files and the summary against separately run simulations, and bad lists."""

from __future__ import annotations

import csv
import statistics
import subprocess
import sys

import pytest

from app.core.algorithms import AgentConfig
from app.core.metrics import REPORT_LABELS
from app.services.simulation.batches import SimulationPlan, run_simulation

# --algorithm parenting,jpal-ha x --p-btfq 0.8 x --p-rec 0.5 x --p-atfq 0.8 (the default); 2 trials each.
# The order of larger grids and their files: tests/services/test_sweep.py.
GRID = [("parenting", 0.8), ("jpal-ha", 0.8)]


def jpal(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, timeout=120)


def without_seconds(row: dict[str, object]) -> dict[str, str]:
    return {key: str(value) for key, value in row.items() if key != "seconds"}


def test_sweep_files_and_summary_equal_separate_runs_with_the_same_seed(tmp_path):
    out = tmp_path / "sweep"
    args = ["sweep", "--algorithm", "parenting,jpal-ha", "--p-btfq", "0.8", "--p-rec", "0.5"]
    args += ["--trials", "2", "--seed", "13", "--out", str(out), "--no-progress"]
    with subprocess.Popen(
        [sys.executable, "-m", "app.cli", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    ) as process:
        # the separate runs go on meanwhile, in this process: one simulation per configuration
        separate = {
            (algorithm, p): run_simulation(
                SimulationPlan(AgentConfig.for_algorithm(algorithm, p_btfq=p, p_rec=0.5, p_atfq=0.8), 2, seed=13)
            )
            for algorithm, p in GRID
        }
        stdout, stderr = process.communicate(timeout=300)
    assert process.returncode == 0, stderr
    names = [f"{algorithm}_btfq{p}_rec0.5_atfq0.8.csv" for algorithm, p in GRID]
    assert sorted(path.name for path in out.iterdir()) == sorted([*names, "summary.csv"])
    for (key, results), name in zip(separate.items(), names, strict=True):
        rows = list(csv.DictReader((out / name).open(encoding="utf-8")))
        assert [without_seconds(row) for row in rows] == [without_seconds(r.as_row()) for r in results], key
    summary = list(csv.DictReader((out / "summary.csv").open(encoding="utf-8")))
    assert [(row["algorithm"], float(row["p_btfq"])) for row in summary] == GRID
    for row, results, name in zip(summary, separate.values(), names, strict=True):
        assert (row["p_rec"], row["p_atfq"], row["trials"], row["seed"]) == ("0.5", "0.8", "2", "13")
        assert row["trials_csv"] == name and float(row["seconds"]) > 0
        optimal = [r.counters.as_dict() for r in results if r.optimal_found]
        assert int(row["not_optimal"]) == len(results) - len(optimal)
        for counter in REPORT_LABELS:
            values = [trial[counter] for trial in optimal]
            assert float(row[f"{counter}_mean"]) == pytest.approx(statistics.fmean(values), abs=1e-6), counter
            assert float(row[f"{counter}_sd"]) == pytest.approx(statistics.pstdev(values), abs=1e-6), counter
    table = stdout.splitlines()
    assert table[0].split()[:5] == ["algorithm", "p_BTFQ", "p_REC", "p_ATFQ", "trials"]
    assert [line.split()[:2] for line in table[1:3]] == [[a, str(p)] for a, p in GRID]
    first = summary[0]
    assert f"{float(first['steps_mean']):.2f} ± {float(first['steps_sd']):.2f}" in table[1]
    assert "2 configurations, seed 13 for each" in table[3]


TEN_VALUES = ",".join(str(i / 10) for i in range(10))
BAD_SWEEPS: dict[str, tuple[list[str], str]] = {
    "empty-item": (["--algorithm", "jpal,,jpal-ha"], "empty item"),
    "trailing-comma": (["--algorithm", "jpal", "--p-rec", "0.5,"], "empty item"),
    "unknown-algorithm": (["--algorithm", "jpal,sarsa"], "'sarsa' is not one of parenting, jpal, jpal-ha"),
    "q-learning": (["--algorithm", "q-learning"], "q-learning has no query probabilities"),
    "duplicate-algorithm": (["--algorithm", "jpal,JPAL"], "repeated"),
    "p-above-one": (["--algorithm", "jpal", "--p-btfq", "0.8,1.5"], "1.5 is not within [0, 1]"),
    "p-negative": (["--algorithm", "jpal", "--p-atfq", "-0.1"], "--p-atfq"),
    "p-not-a-number": (["--algorithm", "jpal", "--p-rec", "0.5,high"], "'high' is not a number"),
    "p-nan": (["--algorithm", "jpal", "--p-rec", "nan"], "not within [0, 1]"),
    "p-duplicate": (["--algorithm", "jpal", "--p-btfq", "0.8,0.80"], "repeated"),
    "grid-too-big": (
        [
            "--algorithm",
            "parenting,jpal,jpal-ha",
            "--p-btfq",
            TEN_VALUES,
            "--p-rec",
            "0.1,0.2,0.3",
            "--p-atfq",
            "0,1,0.5",
        ],
        "the grid has 270 configurations; at most 256",
    ),
    "zero-trials": (["--algorithm", "jpal", "--trials", "0"], "--trials"),
    "address-without-ray": (["--algorithm", "jpal", "--address", "auto"], "'--address': needs --backend ray"),
    "workers-with-ray": (["--algorithm", "jpal", "--backend", "ray", "--workers", "2"], "'--workers'"),
    "lockstep-with-ray": (["--algorithm", "jpal", "--backend", "ray", "--lockstep", "4"], "'--lockstep'"),
    "lockstep-zero": (["--algorithm", "jpal", "--lockstep", "0"], "--lockstep"),
}


@pytest.mark.parametrize("name", list(BAD_SWEEPS))
def test_bad_sweep_flags_exit_non_zero_with_one_line(name, tmp_path):
    args, message = BAD_SWEEPS[name]
    result = jpal("sweep", *args, "--out", str(tmp_path / "sweep"))
    assert result.returncode != 0
    assert result.stderr.startswith("jpal: error: ") and result.stderr.count("\n") == 1, result.stderr
    assert message in result.stderr and "Traceback" not in result.stderr
    assert not (tmp_path / "sweep").exists()  # nothing ran


def test_sweep_needs_out_and_refuses_a_file(tmp_path):
    missing = jpal("sweep", "--algorithm", "jpal")
    assert missing.returncode != 0 and "Missing option '--out'" in missing.stderr
    a_file = tmp_path / "taken"
    a_file.write_text("x", encoding="utf-8")
    result = jpal("sweep", "--algorithm", "jpal", "--out", str(a_file))
    assert result.returncode != 0 and result.stderr.count("\n") == 1 and "is a file" in result.stderr
