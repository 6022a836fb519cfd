#!/usr/bin/env python3
"""Write this machine signature's pinned results: results/pins/SIGNATURE.json.

    .venv/bin/python scripts/write-pins.py [--runs exact,fast,...]

For each pinned run of results/pins/runs.json it checks out the commit that wrote the stored run
(a detached git worktree in a temporary folder), runs that commit's own `jpal simulate` there for
the run's first trials with the run's flags, and stores their rows under this machine's
signature. The pins are the old code's bits on this machine, not the current code's: a new
signature's set cannot absorb a change of results, which tests/pinned_results.py then catches.
Those tests check the current code against the set of their signature; on a signature with no
set they check the statistics instead (docs/reproducing-table1.md).

The worktrees run with this venv's Python and packages (the pinned commits share its
dependencies: torch 2.13.0 throughout).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PINS = ROOT / "results" / "pins"
RUN_MAIN = "import sys; from app.cli import main; sys.argv[0] = 'jpal'; main()"


def simulate_in(worktree: Path, algorithm: str, spec: dict, plan: dict, out: Path) -> list[dict[str, str]]:
    args = ["simulate", "--algorithm", algorithm, "--setting", "conservative", "--trials", str(plan["trials"])]
    args += ["--seed", str(plan["seed"]), "--workers", "1", "--no-progress", "--out", str(out), *spec["flags"]]
    environment = os.environ | {"PYTHONPATH": str(worktree), "JPAL_DATA_DIR": str(out.parent / "data")}
    subprocess.run(
        [sys.executable, "-c", RUN_MAIN, *args], cwd=worktree, env=environment, check=True, stdout=subprocess.DEVNULL
    )
    with out.open() as rows:
        return [{key: value for key, value in row.items() if key != "seconds"} for row in csv.DictReader(rows)]


def write_run(name: str, spec: dict, plan: dict, scratch: Path) -> dict:
    worktree = scratch / name
    subprocess.run(
        ["git", "-C", str(ROOT), "worktree", "add", "--detach", "--quiet", str(worktree), spec["commit"]], check=True
    )
    try:
        started = time.monotonic()
        rows = {
            alg: simulate_in(worktree, alg, spec, plan, scratch / f"{name}-{alg}.csv") for alg in plan["algorithms"]
        }
        print(
            f"{name}: {plan['trials']} trials x {len(rows)} algorithms at {spec['commit'][:10]} "
            f"in {time.monotonic() - started:.0f} s",
            flush=True,
        )
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(worktree)], check=False)
    return {"commit": spec["commit"], "flags": spec["flags"], "rows": rows}


def main() -> None:
    plan = json.loads((PINS / "runs.json").read_text())
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", default=",".join(plan["runs"]), help="comma-separated names from runs.json")
    names = parser.parse_args().runs.split(",")
    unknown = [name for name in names if name not in plan["runs"]]
    if unknown:
        parser.error(f"no pinned run named {', '.join(unknown)} (runs.json has {', '.join(plan['runs'])})")

    sys.path.insert(0, str(ROOT))
    from app.core.machine import machine_signature

    signature = machine_signature()
    target = PINS / f"{signature.slug}.json"
    pins = json.loads(target.read_text()) if target.exists() else {"signature": signature.as_dict(), "runs": {}}
    with tempfile.TemporaryDirectory(prefix="jpal-pins-") as scratch:
        for name in names:
            pins["runs"][name] = write_run(name, plan["runs"][name], plan, Path(scratch))
            pins["runs"][name]["written"] = datetime.now(UTC).strftime("%Y-%m-%d")
            target.write_text(json.dumps(pins, indent=1, sort_keys=True) + "\n")
    print(f"wrote {target.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
