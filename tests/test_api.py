"""The notebook API: same trials as `jpal simulate --out`, bundles into typed frames, statistics."""

import subprocess
import sys

import pytest

from app import api


@pytest.mark.subprocess
def test_run_trials_has_the_columns_and_values_of_simulate_out(tmp_path):
    out = tmp_path / "trials.csv"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "app.cli",
            "simulate",
            "--algorithm",
            "jpal-ha",
            "--trials",
            "2",
            "--seed",
            "7",
            "--out",
            str(out),
            "--no-progress",
            "--format",
            "json",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    frame = api.run_trials("jpal-ha", trials=2, seed=7)
    stored = api.read_trials_csv(out)
    assert list(frame.columns) == list(stored.columns)
    columns = [c for c in frame.columns if c != "seconds"]  # wall time differs run to run
    assert frame[columns].to_dict("records") == stored[columns].to_dict("records")


def test_compare_gives_the_pages_tables():
    groups = {
        "jpal": [{"deaths": v, "optimal_found": True} for v in (1, 2, 3)],
        "jpal-ha": [{"deaths": v, "optimal_found": True} for v in (7, 8, 9)] + [{"deaths": 0, "optimal_found": False}],
    }
    tables = api.compare(groups, metrics=["deaths"])
    assert set(tables) == {"summary", "kruskal", "dunn"}
    assert list(tables["summary"]["n"]) == [3, 3]  # the trial without the optimal policy is left out
    assert tables["dunn"]["cliffs_delta"].tolist() == [-1.0]
    assert tables["kruskal"]["epsilon_squared"].iloc[0] == pytest.approx(tables["kruskal"]["h"].iloc[0] / 5)
