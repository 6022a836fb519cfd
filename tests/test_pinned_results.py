"""The pins themselves: every signature's set is complete and well formed, and the statistical
check that stands in for a missing set accepts the stored run's own trials and refuses a shifted
copy of them (so a machine without pins still catches a change of results)."""

import json
import re

import pytest

from app.core.machine import MachineSignature, machine_signature
from tests.pinned_results import COUNTERS, PINS, PLAN, PinsMissing, assert_same_statistics, stored_run

SIGNATURE_SETS = sorted(path for path in PINS.glob("*.json") if path.name != "runs.json")


def test_the_machine_signature_names_what_picks_the_kernels():
    signature = machine_signature()
    assert signature.capability and signature.torch and signature.blas
    assert re.fullmatch(r"[a-z0-9._+-]+", signature.slug)
    fields = {key: value for key, value in signature.as_dict().items() if key != "slug"}
    assert MachineSignature(**fields) == signature
    assert MachineSignature(**(fields | {"capability": "AVX512"})).slug != signature.slug


def test_there_is_at_least_one_signature_set():
    assert SIGNATURE_SETS


@pytest.mark.parametrize("path", SIGNATURE_SETS, ids=lambda path: path.stem)
def test_each_signature_set_pins_every_run_for_every_algorithm(path):
    pins = json.loads(path.read_text())
    assert path.stem == MachineSignature(**{k: v for k, v in pins["signature"].items() if k != "slug"}).slug
    assert set(pins["runs"]) == set(PLAN["runs"])
    for name, run in pins["runs"].items():
        assert run["commit"] == PLAN["runs"][name]["commit"], name  # written by the commit that wrote the run
        assert set(run["rows"]) == set(PLAN["algorithms"]), name
        for algorithm, rows in run["rows"].items():
            assert [int(row["trial"]) for row in rows] == list(range(PLAN["trials"])), (name, algorithm)
            assert all(row["seed"] == str(PLAN["seed"]) for row in rows)
            assert all(counter in row for row in rows for counter in COUNTERS)


def test_the_statistical_check_accepts_trials_of_the_stored_run_itself():
    sample = stored_run("fast", "parenting")[500:520]
    with pytest.warns(PinsMissing, match="write-pins"):
        assert_same_statistics("fast", "parenting", sample)


@pytest.mark.parametrize(("counter", "shift"), [("btfqs", 8), ("steps", 40), ("deaths", 1)])
def test_the_statistical_check_refuses_a_shifted_counter(counter, shift):
    sample = [row | {counter: str(int(row[counter]) + shift)} for row in stored_run("fast", "parenting")[500:520]]
    with pytest.raises(AssertionError, match=counter):
        assert_same_statistics("fast", "parenting", sample)
