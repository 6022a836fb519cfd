"""The pinned results of this machine's signature, and the statistical check where it has none.

A named numerics must keep computing what it computed. Its bits are the same on every machine of
one signature (app.core.machine) and differ across signatures, so the pins are kept per
signature: results/pins/SIGNATURE.json holds the first trials of each pinned run
(results/pins/runs.json) as the commit that wrote that run computes them on such a machine
(scripts/write-pins.py). A test compares the current code's trials with them bit for bit.

On a signature with no pins the test runs ``STATISTICAL_TRIALS`` trials instead and checks each
counter's mean against the stored 1000-trial run: within ``TOLERANCE_SE`` standard errors of the
difference of two means (the stored run's spread for both). With 20 trials that catches a shift
of about 0.9 of a counter's standard deviation (for fast Parenting: BTFQs off by 5.5 of a mean
of 25.8, answers by 7.3 of 30.4; the heavy-tailed steps and deaths only by 37 and 0.9), not a
small one; it warns (``PinsMissing``) with the command that adds the signature's pins, so that
the weaker check is never taken silently.
"""

from __future__ import annotations

import csv
import functools
import json
import math
import statistics
import warnings
from pathlib import Path

from app.core.machine import machine_signature

RESULTS = Path(__file__).resolve().parents[1] / "results"
PINS = RESULTS / "pins"
PLAN = json.loads((PINS / "runs.json").read_text())
COUNTERS = ("deaths", "btfqs", "recordings", "atfqs", "steps", "answers", "memory_size")
STATISTICAL_TRIALS = 20
TOLERANCE_SE = 4.0


class PinsMissing(UserWarning):
    """This machine's signature has no pins for a run: only its statistics were checked."""


@functools.cache
def _signature_pins() -> dict:
    path = PINS / f"{machine_signature().slug}.json"
    return json.loads(path.read_text())["runs"] if path.exists() else {}


def pinned_rows(run: str, algorithm: str) -> list[dict[str, str]] | None:
    """The run's pinned first trials on this machine's signature, or None if it has none."""
    pinned = _signature_pins().get(run)
    return None if pinned is None else pinned["rows"][algorithm]


def stored_run(run: str, algorithm: str) -> list[dict[str, str]]:
    """All trials of the stored run (results/REFERENCE/ALGORITHM-conservative.csv)."""
    path = RESULTS / PLAN["runs"][run]["reference"] / f"{algorithm}-conservative.csv"
    with path.open() as rows:
        return list(csv.DictReader(rows))


def assert_same_bits(computed: dict[int, dict], pinned: list[dict[str, str]]) -> None:
    for row in pinned:
        got = computed[int(row["trial"])]
        assert {column: str(got[column]) for column in row} == row, f"trial {row['trial']}"


def assert_same_statistics(run: str, algorithm: str, computed: list[dict]) -> None:
    """Each counter's mean over ``computed`` within ``TOLERANCE_SE`` standard errors of the stored
    run's; warns that the pins of this signature are missing."""
    stored = stored_run(run, algorithm)
    for counter in COUNTERS:
        reference = [float(row[counter]) for row in stored]
        spread = statistics.pstdev(reference)
        error = spread * math.sqrt(1 / len(computed) + 1 / len(reference))
        mean = statistics.fmean(float(row[counter]) for row in computed)
        bound = TOLERANCE_SE * error + 1e-9
        assert abs(mean - statistics.fmean(reference)) <= bound, (run, algorithm, counter, mean, bound)
    warnings.warn(
        PinsMissing(
            f"no pins of {run!r} for machine signature {machine_signature().slug}: checked {len(computed)} "
            f"trials' means against results/{PLAN['runs'][run]['reference']} (within {TOLERANCE_SE:g} SE); "
            "add this signature's pins with `.venv/bin/python scripts/write-pins.py`"
        ),
        stacklevel=2,
    )
