"""The Ray backend: batching, and against a real local Ray (2 CPUs, started here) the per-trial
results of the local backend, from the service and from `jpal simulate --backend ray --save`."""

from __future__ import annotations

import csv
import os
import subprocess
import sys

import pytest

from app.core.algorithms import AgentConfig
from app.db.engine import make_engine, make_session_factory
from app.services.simulation.batches import SimulationPlan, run_simulation
from app.services.simulation.ray_backend import RayBackend, batches, check_address, default_batch_size, runtime_env
from app.services.simulation.runs import get_run, runs_with_trials


def comparable(row: dict[str, object]) -> dict[str, str]:
    """A trial's CSV row without its timing, as text (as read back from a CSV)."""
    return {key: str(value) for key, value in row.items() if key != "seconds"}


def test_batches_cover_every_trial_once_in_order():
    assert batches(10, 4) == [range(0, 4), range(4, 8), range(8, 10)]
    assert batches(3, 5) == [range(0, 3)]
    assert batches(1, 1) == [range(0, 1)]
    with pytest.raises(ValueError, match="at least 1"):
        batches(3, 0)


def test_default_batch_size_gives_about_four_tasks_per_cpu():
    assert default_batch_size(100, 2) == 13  # ceil(100 / 8)
    assert default_batch_size(8, 2) == 1
    assert default_batch_size(9, 2) == 2
    assert default_batch_size(1, 64) == 1
    assert default_batch_size(5000, 64) == 20


@pytest.mark.parametrize("address", ["auto", "local", "10.0.0.5:6379", "head.example.org:6379", "ray://10.0.0.5:10001"])
def test_addresses_ray_can_take(address):
    assert check_address(address) == address


@pytest.mark.parametrize(
    "address", ["", "nonsense", "10.0.0.5", "host:0", "host:70000", "host:port", "a b:1", "http://h:1"]
)
def test_addresses_refused(address):
    with pytest.raises(ValueError, match="auto, local, HOST:PORT"):
        check_address(address)


@pytest.fixture(scope="module")
def ray_address():
    import ray

    context = ray.init(
        address="local",  # a new Ray, even where an earlier `ray start` left its address behind
        num_cpus=2,
        include_dashboard=False,
        object_store_memory=80 * 2**20,
        logging_level="WARNING",
        log_to_driver=False,
        runtime_env=runtime_env(),  # the workers run this checkout's code, as `jpal` arranges
    )
    yield context.address_info["address"]
    ray.shutdown()


@pytest.mark.subprocess
def test_ray_trials_equal_local_ones_ordered_with_a_callback_per_trial(ray_address):
    plan = SimulationPlan(agent=None, trials=13, seed=5)  # Q-learning trials take milliseconds
    seen: list[int] = []
    on_ray = RayBackend(batch_size=4).run(plan, on_trial_done=lambda result: seen.append(result.index))
    local = run_simulation(plan)
    assert [r.index for r in on_ray] == list(range(13))
    assert sorted(seen) == list(range(13))
    assert [comparable(r.as_row()) for r in on_ray] == [comparable(r.as_row()) for r in local]


@pytest.mark.subprocess
def test_cli_ray_backend_rows_and_stored_run_equal_the_local_backend(ray_address, tmp_path):
    out = tmp_path / "ray.csv"
    env = {**os.environ, "JPAL_DATA_DIR": str(tmp_path)}
    env.pop("JPAL_DATABASE_URL", None)
    args = ["simulate", "--algorithm", "jpal-ha", "--trials", "2", "--seed", "11", "--backend", "ray"]
    args += ["--address", ray_address, "--batch-size", "1", "--out", str(out), "--save", "--no-progress"]
    command = [sys.executable, "-m", "app.cli", *args]
    with subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env) as process:
        # the local reference runs meanwhile, in this process
        local = run_simulation(SimulationPlan(agent=AgentConfig.for_algorithm("jpal-ha"), trials=2, seed=11))
        stdout, stderr = process.communicate(timeout=300)
    assert process.returncode == 0, stderr
    rows = list(csv.DictReader(out.open(encoding="utf-8")))
    assert [comparable(row) for row in rows] == [comparable(r.as_row()) for r in local]
    assert "stored as simulation run 1" in stdout
    engine = make_engine(f"sqlite:///{tmp_path / 'jpal.sqlite3'}")
    try:
        factory = make_session_factory(engine)
        assert get_run(factory, 1).status == "finished"
        _, stored = runs_with_trials(factory, [1])
    finally:
        engine.dispose()
    by_index = {trial.trial_index: trial for trial in stored}
    assert sorted(by_index) == [0, 1]
    assert [by_index[r.index].counters for r in local] == [r.counters.as_dict() for r in local]
    assert [by_index[r.index].optimal_found for r in local] == [r.optimal_found for r in local]
