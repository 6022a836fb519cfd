import json
import os
import subprocess
import sys
import threading
import time
from datetime import timedelta

import pytest
from sqlalchemy import select

from app.core.algorithms import AgentConfig
from app.core.machine import machine_signature
from app.core.metrics import Counters
from app.core.trial import TrialResult
from app.db.engine import make_engine, make_session_factory
from app.db.models import SimulationRun, SimulationTrial, utc_now
from app.services.simulation import batches as simulation
from app.services.simulation import runs as simulation_runs
from app.services.simulation.batches import SimulationPlan, run_simulation
from app.services.simulation.runs import (
    DashboardRunner,
    RunError,
    RunnerBusy,
    RunRequest,
    create_run,
    execute_run,
    parse_dashboard_form,
    trial_groups,
)
from tests.databases import jpal_env


@pytest.fixture
def factory(database_url):
    engine = make_engine(database_url)
    yield make_session_factory(engine)
    engine.dispose()


def stored_run(factory, run_id: int) -> tuple[SimulationRun, list[SimulationTrial]]:
    with factory() as db:
        run = db.get(SimulationRun, run_id)
        trials = db.scalars(select(SimulationTrial).where(SimulationTrial.run_id == run_id)).all()
    return run, sorted(trials, key=lambda t: t.trial_index)


def fake_results(plan: SimulationPlan, workers: int = 1, on_trial_done=None) -> list[TrialResult]:
    results = []
    for index in range(plan.trials):
        counters = Counters(deaths=index, btfqs=10 + index, steps=20)
        results.append(TrialResult(index, plan.seed, counters, index % 2 == 0, 5, 7, 0.01))
        if on_trial_done:
            on_trial_done(results[-1])
    return results


def test_a_stored_run_has_the_trials_and_counters_of_run_simulation_and_commits_as_it_goes(factory, monkeypatch):
    monkeypatch.setattr(simulation_runs, "BATCH_SECONDS", 0.0)  # commit after every trial
    run_id = create_run(factory, RunRequest("parenting", trials=2, seed=5, label="tiny"), source="cli")
    assert stored_run(factory, run_id)[0].status == "queued"
    seen = []

    def observe(result: TrialResult) -> None:
        run, trials = stored_run(factory, run_id)
        seen.append((run.status, run.trials_done, len(trials)))

    execute_run(factory, run_id, on_trial_done=observe)
    assert seen == [("running", 1, 1), ("running", 2, 2)]
    run, trials = stored_run(factory, run_id)
    assert (run.status, run.trials_done, run.error, run.label) == ("finished", 2, None, "tiny")
    assert run.machine == machine_signature().slug
    assert run.seconds > 0 and run.finished_at is not None
    direct = run_simulation(SimulationPlan(agent=AgentConfig.for_algorithm("parenting"), trials=2, seed=5))
    assert [t.trial_index for t in trials] == [0, 1]
    assert [t.counters for t in trials] == [r.counters.as_dict() for r in direct]
    assert [t.optimal_found for t in trials] == [r.optimal_found for r in direct]
    assert all(t.seconds > 0 for t in trials)


def test_a_failing_run_is_marked_failed_with_its_error(factory, monkeypatch):
    def explode(plan, workers=1, on_trial_done=None):
        raise RuntimeError("the network\nexploded")

    monkeypatch.setattr(simulation, "run_simulation", explode)
    run_id = create_run(factory, RunRequest("jpal", trials=3), source="cli")
    with pytest.raises(RuntimeError):
        execute_run(factory, run_id)
    run, trials = stored_run(factory, run_id)
    assert run.status == "failed" and run.error == "RuntimeError: the network exploded" and trials == []
    with pytest.raises(RunError, match="failed, not queued"):
        execute_run(factory, run_id)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"algorithm": "q-learning"}, "algorithm must be one of parenting, jpal, jpal-ha"),
        ({"setting": "reckless"}, "setting must be one of"),
        ({"trials": "0"}, "trials must be within [1, 5000]"),
        ({"trials": "5001"}, "trials must be within [1, 5000]"),
        ({"trials": "two"}, "trials must be a whole number"),
        ({"seed": "-1"}, "seed must be within"),
        ({"seed": str(2**63)}, "seed must be within"),
        ({"label": "x" * 201}, "label must be at most 200"),
    ],
)
def test_bad_dashboard_form_fields_are_refused_with_one_line(fields, message):
    form = {"algorithm": "jpal-ha", "setting": "relaxed", "trials": "10", "seed": "3", "label": " ok ", **fields}
    with pytest.raises(RunError) as error:
        parse_dashboard_form(**form)
    assert message in str(error.value) and "\n" not in str(error.value)


def test_a_good_dashboard_form_gives_the_settings_probabilities():
    request = parse_dashboard_form("jpal-ha", "relaxed", " 10", "3", " first ")
    assert (request.trials, request.seed, request.label) == (10, 3, "first")
    assert request.probabilities() == (0.8, 0.5, 0.5)
    assert RunRequest("jpal", p_rec=0.3).probabilities() == (0.95, 0.3, 0.8)


def test_trials_are_grouped_by_algorithm_or_run_and_non_optimal_ones_counted(factory):
    runs = []
    for algorithm, trials in (("jpal", 3), ("parenting", 2), ("jpal", 1)):
        runs.append(create_run(factory, RunRequest(algorithm, trials=trials), source="cli"))
    with factory() as db, db.begin():
        for run_id in runs:
            run = db.get(SimulationRun, run_id)
            results = fake_results(SimulationPlan(agent=None, trials=run.trials, seed=0))
            db.add_all(
                SimulationTrial(
                    run_id=run_id,
                    trial_index=r.index,
                    optimal_found=r.optimal_found,
                    counters=r.counters.as_dict(),
                    seconds=r.seconds,
                )
                for r in results
            )
    stored, trials = simulation_runs.runs_with_trials(factory, runs)
    groups, not_optimal = trial_groups(stored, trials, "algorithm")
    assert list(groups) == ["parenting", "jpal"]  # the paper's order
    assert [row["deaths"] for row in groups["jpal"]] == [0, 2, 0] and not_optimal == {"parenting": 1, "jpal": 1}
    by_run, _ = trial_groups(stored, trials, "run")
    assert list(by_run) == [
        f"#{runs[0]} jpal (conservative)",
        f"#{runs[1]} parenting (conservative)",
        f"#{runs[2]} jpal (conservative)",
    ]
    with pytest.raises(RunError, match="no simulation run 999"):
        simulation_runs.runs_with_trials(factory, [runs[0], 999])


def wait_for(condition, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def test_the_dashboard_runner_runs_launches_one_at_a_time_and_refuses_beyond_its_queue(factory, monkeypatch):
    gate = threading.Event()
    running = []

    def blocking(plan, workers=1, on_trial_done=None):
        running.append(plan.seed)
        assert workers == 1
        gate.wait(10)
        return fake_results(plan, workers, on_trial_done)

    monkeypatch.setattr(simulation, "run_simulation", blocking)
    runner = DashboardRunner(factory, max_pending=2)
    first = runner.launch(RunRequest("jpal", trials=2, seed=1))
    second = runner.launch(RunRequest("jpal", trials=2, seed=2))
    with pytest.raises(RunnerBusy, match="already running or queued"):
        runner.launch(RunRequest("jpal", trials=2, seed=3))
    wait_for(lambda: running == [1])
    assert stored_run(factory, second)[0].status == "queued"  # waits for the first
    assert runner.fail_orphans() == 0  # ours are not orphans
    gate.set()
    wait_for(lambda: runner.pending() == 0)
    assert running == [1, 2]
    for run_id in (first, second):
        run, trials = stored_run(factory, run_id)
        assert (run.status, run.trials_done, run.source, len(trials)) == ("finished", 2, "dashboard", 2)


def test_runs_left_unfinished_by_an_earlier_server_are_marked_failed_but_cli_runs_are_not(factory):
    left_running = create_run(factory, RunRequest("jpal", trials=2), source="dashboard")
    left_queued = create_run(factory, RunRequest("jpal", trials=2), source="dashboard")
    cli_running = create_run(factory, RunRequest("jpal", trials=2), source="cli")  # another process may run it
    with factory() as db, db.begin():
        for run_id in (left_running, cli_running):
            db.get(SimulationRun, run_id).status = "running"
    assert DashboardRunner(factory).fail_orphans() == 2
    assert stored_run(factory, left_running)[0].status == stored_run(factory, left_queued)[0].status == "failed"
    assert "interrupted" in stored_run(factory, left_running)[0].error
    assert stored_run(factory, cli_running)[0].status == "running"


def test_a_run_going_on_in_another_server_process_is_left_alone_and_counts_against_the_limit(factory, monkeypatch):
    gate = threading.Event()

    def blocking(plan, workers=1, on_trial_done=None):
        gate.wait(10)
        return fake_results(plan, workers, on_trial_done)

    monkeypatch.setattr(simulation, "run_simulation", blocking)
    first, second = DashboardRunner(factory, max_pending=2), DashboardRunner(factory, max_pending=2)  # two workers
    running = first.launch(RunRequest("jpal", trials=2, seed=1))
    wait_for(lambda: stored_run(factory, running)[0].status == "running")
    assert second.fail_orphans() == 0
    assert second.pending() == 1
    other = second.launch(RunRequest("jpal", trials=2, seed=2))  # runs in the second worker's own thread
    with pytest.raises(RunnerBusy, match="2 simulation runs are already running or queued"):
        first.launch(RunRequest("jpal", trials=2, seed=3))
    gate.set()
    wait_for(lambda: first.pending() == 0)
    for run_id, runner in ((running, first), (other, second)):
        run, trials = stored_run(factory, run_id)
        assert (run.status, run.owner, len(trials)) == ("finished", runner.owner, 2)
    assert first.owner != second.owner


def test_a_run_whose_server_process_stopped_beating_for_a_minute_is_marked_failed(factory):
    run_id = create_run(factory, RunRequest("jpal", trials=2), source="dashboard", owner="gone:1:dead")
    with factory() as db, db.begin():
        db.get(SimulationRun, run_id).status = "running"
    half_a_minute_later = DashboardRunner(factory, clock=lambda: utc_now() + timedelta(seconds=30))
    assert half_a_minute_later.fail_orphans() == 0
    assert stored_run(factory, run_id)[0].status == "running"
    a_minute_later = DashboardRunner(factory, clock=lambda: utc_now() + timedelta(seconds=61))
    assert a_minute_later.pending() == 0  # a dead process's run does not hold a place
    assert a_minute_later.fail_orphans() == 1
    run = stored_run(factory, run_id)[0]
    assert run.status == "failed" and "interrupted" in run.error


@pytest.mark.subprocess
def test_jpal_simulate_save_stores_the_run_in_the_data_dir(tmp_path, data_dir_database):
    env = jpal_env(tmp_path, data_dir_database)
    args = ["simulate", "--algorithm", "parenting", "--trials", "1", "--seed", "4", "--save", "--label", "from cli"]
    args.append("--exact")  # stored with the run
    completed = subprocess.run(
        [sys.executable, "-m", "app.cli", *args, "--format", "json", "--no-progress"],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert completed.returncode == 0, completed.stderr
    report = json.loads(completed.stdout)
    engine = make_engine(data_dir_database)
    try:
        run, trials = stored_run(make_session_factory(engine), report["run_id"])
    finally:
        engine.dispose()
    assert (run.status, run.source, run.label, run.trials_done, run.seed) == ("finished", "cli", "from cli", 1, 4)
    assert run.numerics == "exact" and simulation_runs.plan_of(run).numerics == "exact"
    assert run.machine == report["machine"]["slug"]  # the signature of the process that ran the trials
    assert [t.counters["btfqs"] for t in trials] == [report["metrics"]["btfqs"]["mean"]]


@pytest.mark.subprocess
def test_jpal_simulate_save_refuses_a_long_label_with_one_line(tmp_path):
    env = {**os.environ, "JPAL_DATA_DIR": str(tmp_path)}
    completed = subprocess.run(
        [
            sys.executable,
            "-m",
            "app.cli",
            "simulate",
            "--algorithm",
            "jpal",
            "--trials",
            "1",
            "--save",
            "--label",
            "x" * 201,
        ],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert completed.returncode != 0
    assert completed.stderr.strip() == "jpal: error: label must be at most 200 characters"
