"""``jpal plan`` and ``jpal fit-human`` answer bad input with one ``jpal: error:`` line, before
simulating anything; a plan from per-trial CSV pools prints its table and writes CSV and PNG."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TABLE1 = ROOT / "results" / "table1"


def jpal(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "app.cli", *args], capture_output=True, text=True, cwd=ROOT, timeout=300, check=False
    )


def _model_of_version(tmp_path: Path, version: int) -> Path:
    path = tmp_path / "model.json"
    path.write_text(json.dumps({"format": "jpal-human-model", "version": version, "kinds": {}}), encoding="utf-8")
    return path


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--counter", "kills"], "unknown counter 'kills'"),
        (["--sizes", "1,8"], "size 1 per arm is too small"),
        (["--sizes", "8,x"], "'x' is not a whole number"),
        (["--algorithm", "jpal,sarsa"], "'sarsa' is not one of"),
        (["--human-model", "{v2}"], "human model version 2 is not supported (this jpal reads version 1)"),
        (["--counter", "minutes"], "the minutes counter needs a human model with response times"),
        (["--answer-check", "retry"], "needs --human-model"),
    ],
)
def test_bad_plan_input_answers_one_line(tmp_path, args, message):
    args = [a.replace("{v2}", str(_model_of_version(tmp_path, 2))) for a in args]
    base = ["plan", "--algorithm", "parenting,jpal-ha", "--pool-trials", "2"]
    if "--algorithm" in args:
        base = ["plan", "--pool-trials", "2"]
    result = jpal(*base, *args)
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("jpal: error:")
    assert message in lines[0]


def test_fit_human_needs_a_study_or_mistakes(tmp_path):
    result = jpal("fit-human", "--out", str(tmp_path / "m.json"))
    assert result.returncode != 0
    assert result.stderr.strip().startswith("jpal: error:") and len(result.stderr.strip().splitlines()) == 1


def test_a_plan_from_csv_pools_writes_its_table_and_plot(tmp_path):
    out = tmp_path / "plan.csv"
    result = jpal(
        "plan",
        "--algorithm",
        "parenting,jpal-ha",
        "--sizes",
        "8,64",
        "--studies",
        "50",
        "--pool",
        f"parenting={TABLE1 / 'parenting-conservative.csv'}",
        "--pool",
        f"jpal-ha={TABLE1 / 'jpal-ha-conservative.csv'}",
        "--out",
        str(out),
        "--no-progress",
    )
    assert result.returncode == 0, result.stderr
    assert "pools: parenting 1000 trials, jpal-ha 1000 trials" in result.stdout
    with out.open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["counter"], r["comparison"], r["size_per_arm"]) for r in rows] == [
        ("deaths", "parenting vs jpal-ha", "8"),
        ("deaths", "parenting vs jpal-ha", "64"),
    ]
    assert all(0 <= float(r["power_low"]) <= float(r["power"]) <= float(r["power_high"]) <= 1 for r in rows)
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    "command",
    [
        ["simulate", "--algorithm", "jpal-ha", "--trials", "2"],
        ["sweep", "--algorithm", "jpal-ha", "--trials", "2", "--out", "{out}"],
    ],
)
def test_a_human_model_with_lockstep_is_refused_in_one_line(tmp_path, command):
    """The lockstep numerics cannot answer with a human model: refused, not silently the oracle."""
    model = tmp_path / "m.json"
    model.write_text(json.dumps({"format": "jpal-human-model", "version": 1, "kinds": {}}), encoding="utf-8")
    out = tmp_path / "sweep"
    args = [a.replace("{out}", str(out)) for a in command]
    result = jpal(*args, "--human-model", str(model), "--lockstep", "2", "--no-progress")
    assert result.returncode != 0
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("jpal: error:"), result.stderr
    assert "--human-model" in lines[0] and "cannot be combined with --lockstep" in lines[0]
    assert not out.exists() and "trial" not in result.stdout  # nothing was simulated
