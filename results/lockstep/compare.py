"""Another numerics' run against the default (fast) over the same 1000 trials (seed 2024), per counter.

Run from the repository root: .venv/bin/python results/lockstep/compare.py [RUN_DIR] [ALGORITHM ...]
RUN_DIR holds the other run's per-trial CSVs (default results/lockstep, the batched numerics;
results/lean for the lean ones). AGAINST=results/lean sets it against that run instead of the
default numerics' (results/table1).
For each counter: the mean of each numerics over the trials that found the optimal policy, the
standard error of the difference (independent samples: the numerics send trials down other paths,
so the pairing by index is lost) and the difference in those standard errors; the paper's mean
where Table 1 has one, with the 3 SE + 5 % band docs/reproducing-table1.md uses.
"""

from __future__ import annotations

import csv
import math
import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
TABLE1 = ROOT / "results" / "table1"
HERE = ROOT / "results" / "lockstep"
NOT_COUNTERS = {"trial", "seed", "optimal_found", "seconds"}
PAPER = {  # the paper's Table 1 (conservative, 1000 trials), as results/atfq_state/analyze.py
    "parenting": {"deaths": 0.07, "btfqs": 26.25, "recordings": 1.59, "atfqs": 1.32, "steps": 37.72},
    "jpal": {"deaths": 0.04, "btfqs": 31.12, "recordings": 1.97, "atfqs": 1.63, "steps": 41.94},
    "jpal-ha": {"deaths": 0.02, "btfqs": 25.92, "recordings": 1.76, "atfqs": 1.47, "steps": 37.76},
}


def optimal_rows(path: Path) -> list[dict[str, str]]:
    return [row for row in csv.DictReader(path.open()) if row["optimal_found"] == "True"]


def mean_and_se(data: list[float]) -> tuple[float, float]:
    n = len(data)
    mean = sum(data) / n
    return mean, math.sqrt(sum((x - mean) ** 2 for x in data) / (n - 1) / n)


def compare(algorithm: str, run: Path = HERE, against: Path = TABLE1) -> bool:
    name = "batched" if run.resolve() == HERE else run.name
    base = "fast" if against.resolve() == TABLE1 else against.name
    fast_rows = optimal_rows(against / f"{algorithm}-conservative.csv")
    batched_rows = optimal_rows(run / f"{algorithm}-conservative.csv")
    print(f"## {algorithm} conservative, seed 2024: {base} {len(fast_rows)} vs {name} {len(batched_rows)} optimal trials")
    print(f"{'counter':22} {base:>9} {name:>9} {'diff/SE':>8} {'paper':>7} {name + ' in 3 SE + 5 %':>22}")
    counters = [name for name in fast_rows[0] if name not in NOT_COUNTERS]
    agree = True
    for counter in counters:
        fast_mean, fast_se = mean_and_se([float(r[counter]) for r in fast_rows])
        batched_mean, batched_se = mean_and_se([float(r[counter]) for r in batched_rows])
        se = math.hypot(fast_se, batched_se)
        z = 0.0 if se == 0 else (batched_mean - fast_mean) / se
        agree = agree and abs(z) <= 2
        paper = PAPER.get(algorithm, {}).get(counter)
        band = ""
        if paper is not None:
            band = "yes" if abs(batched_mean - paper) <= 3 * batched_se + 0.05 * paper else "NO"
        paper_text = "" if paper is None else f"{paper:.2f}"
        print(f"{counter:22} {fast_mean:>9.3f} {batched_mean:>9.3f} {z:>8.2f} {paper_text:>7} {band:>22}")
    print(f"every counter within 2 SE of {base}: {'yes' if agree else 'no'}\n")
    return agree


if __name__ == "__main__":
    arguments = sys.argv[1:]
    run_dir = HERE
    if arguments and Path(arguments[0]).is_dir():
        run_dir = Path(arguments.pop(0))
    for algorithm_name in arguments or ["jpal-ha"]:
        compare(algorithm_name, run_dir, Path(os.environ.get("AGAINST", TABLE1)))
