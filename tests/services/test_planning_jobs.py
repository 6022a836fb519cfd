"""Dashboard plans (app.services.planning.plan_form and .jobs): the form's fields parsed, each bad
one refused naming its field; a real tiny plan run in its child process, its progress and its
result stored; a second plan refused while one runs; a plan whose process stopped beating shown
failed."""

from __future__ import annotations

import dataclasses
import json
from datetime import timedelta

import pytest

from app.db import plan_jobs as plan_queries
from app.db.models import Experimenter, PlanJob, utc_now
from app.services.planning import jobs, plan_form
from app.services.planning.model import mistakes_model

TINY = plan_form.PlanForm(
    algorithms=("parenting", "jpal-ha"),
    counters=("deaths", "human_questions"),
    sizes="2,4",
    pool_trials="3",
    studies="20",
    rate="12",
)


@pytest.fixture
def experimenter_id(manager) -> int:
    with manager.session_factory() as db, db.begin():
        account = Experimenter(username="planner", password_hash="test-only", role="experimenter")
        db.add(account)
        db.flush()
        return account.id


def _form(**changes: object) -> plan_form.PlanForm:
    return dataclasses.replace(TINY, **changes)


def test_a_good_form_is_the_plan_it_asks_for():
    parsed = plan_form.parse_plan_form(_form(sizes="4, 2", alpha="0.01"), None, "perfect oracle")
    request = parsed.request
    assert request.algorithms == ("parenting", "jpal-ha") and request.counters == ("deaths", "human_questions")
    assert request.sizes == (2, 4) and request.alpha == 0.01 and request.pool_trials == 3 and request.studies == 20
    assert parsed.rate == 12.0 and request.model is None and not request.retry


@pytest.mark.parametrize(
    ("changes", "field", "message"),
    [
        ({"algorithms": ("jpal",)}, "algorithms", "at least two"),
        ({"algorithms": ("jpal", "sarsa")}, "algorithms", "'sarsa' is not one of"),
        ({"counters": ()}, "counters", "at least one counter"),
        ({"counters": ("kills",)}, "counters", "'kills' is not one of"),
        ({"counters": ("minutes",)}, "counters", "needs a human model with response times"),
        ({"sizes": "1,8"}, "sizes", "must be within [2, 10000]"),
        ({"sizes": "8,x"}, "sizes", "'x' is not a whole number"),
        ({"sizes": "8,8"}, "sizes", "repeated"),
        ({"sizes": ""}, "sizes", "at least one size"),
        ({"alpha": "1.5"}, "alpha", "within (0, 1)"),
        ({"alpha": "nan"}, "alpha", "finite"),
        ({"target": "0"}, "target", "within (0, 1)"),
        ({"pool_trials": "1"}, "pool_trials", "within [2, 2000]"),
        ({"pool_trials": "many"}, "pool_trials", "not a whole number"),
        ({"studies": "0"}, "studies", "within [1, 20000]"),
        ({"seed": "-1"}, "seed", "within [0, "),
        ({"rate": "-3"}, "rate", "at least 0"),
        ({"setting": "bold"}, "setting", "conservative"),
        ({"answer_check": "retry"}, "answer_check", "needs a human model"),
    ],
)
def test_a_bad_field_is_refused_naming_it(changes, field, message):
    with pytest.raises(plan_form.PlanFormError) as raised:
        plan_form.parse_plan_form(_form(**changes), None, "perfect oracle")
    assert raised.value.field == field
    assert str(raised.value).startswith(f"{field}: ") and message in str(raised.value)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("", "paste a human model"),
        ("{not json", "not a JSON document"),
        ('{"format": "jpal-human-model", "version": 2, "kinds": {}}', "version 2 is not supported"),
        (
            '{"format": "jpal-human-model", "version": 1, "kinds": {"pair": {"departures": {"other_move": 2}}}}',
            "[0, 1]",
        ),
        ('{"format": "jpal-human-model", "version": 1, "kinds": {"joke": {}}}', "unknown query kind 'joke'"),
    ],
)
def test_a_pasted_model_is_validated_with_a_clear_error(manager, text, message):
    form = _form(human="json", model_json=text)
    with pytest.raises(plan_form.PlanFormError) as raised:
        plan_form.human_model_of(form, manager.session_factory)
    assert raised.value.field == "model_json" and message in str(raised.value)


def test_an_uploaded_model_is_read_and_a_huge_one_refused(manager):
    document = json.dumps(mistakes_model(0.1).as_json()).encode()
    model, label = plan_form.human_model_of(_form(human="json"), manager.session_factory, document)
    assert model is not None and model.kinds["pair"].departures["other_move"].rate == pytest.approx(0.05)
    assert label == "human model given as JSON"
    with pytest.raises(plan_form.PlanFormError, match="model_file: larger than"):
        plan_form.human_model_of(_form(human="json"), manager.session_factory, b" " * (plan_form.MAX_MODEL_BYTES + 1))


def test_a_study_without_finished_sessions_has_no_model(manager):
    with pytest.raises(plan_form.PlanFormError, match="study_id: no study has id 999"):
        plan_form.human_model_of(_form(human="study", study_id="999"), manager.session_factory)
    with pytest.raises(plan_form.PlanFormError, match="study_id: choose a study"):
        plan_form.human_model_of(_form(human="study", study_id=""), manager.session_factory)


def test_a_plan_whose_process_stopped_beating_is_failed_and_frees_its_place(manager, experimenter_id):
    factory = manager.session_factory
    with factory() as db, db.begin():
        old = utc_now() - timedelta(seconds=jobs.STALE_AFTER_SECONDS + 5)
        db.add(
            PlanJob(
                experimenter_id=experimenter_id,
                request={"algorithms": ["jpal", "jpal-ha"]},
                owner="gone",
                status="running",
                stage="pool jpal",
                done=1,
                total=3,
                heartbeat_at=old,
            )
        )
    runner = jobs.PlanRunner(factory)
    assert runner.fail_stale() == 1
    [job] = jobs.recent_jobs(factory, experimenter_id)
    assert job.status == "failed" and job.error == jobs.ORPHAN_ERROR


@pytest.mark.subprocess  # the plan runs in a spawned child process
def test_a_tiny_plan_runs_in_the_background_and_stores_its_result(manager, experimenter_id):
    factory = manager.session_factory
    runner = jobs.PlanRunner(factory)
    parsed = plan_form.parse_plan_form(TINY, None, "perfect oracle")
    job_id = runner.start(experimenter_id, parsed)
    with pytest.raises(jobs.PlanBusy, match="1 plan is already running"):
        runner.start(experimenter_id, parsed)
    assert jobs.status_json(jobs.job_of(factory, job_id, experimenter_id))["status"] == "running"
    runner.wait(job_id, timeout=600)
    job = jobs.job_of(factory, job_id, experimenter_id)
    assert job.status == "finished", job.error
    status = jobs.status_json(job)
    assert (status["stage"], status["stage_number"], status["stages"]) == ("studies", 3, 3)
    assert status["done"] == status["total"] == 2 * 20
    result = job.result
    assert result is not None and result["pool_sizes"] == {"parenting": 3, "jpal-ha": 3}
    assert [(r["counter"], r["size_per_arm"]) for r in result["rows"]] == [
        ("deaths", 2),
        ("deaths", 4),
        ("human_questions", 2),
        ("human_questions", 4),
    ]
    assert all(0 <= r["power_low"] <= r["power"] <= r["power_high"] <= 1 for r in result["rows"])
    assert result["extrapolated_above"] == 3 and result["minutes"] == {"parenting": None, "jpal-ha": None}
    assert result["cost_known"] is False  # a rate, but the oracle has no response times
    assert job.plot_png is not None and job.plot_png[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(jobs.PlanNotFound):
        jobs.job_of(factory, job_id, experimenter_id + 1)  # another account's plan does not exist for it
    with factory() as db:  # the place is free again
        assert plan_queries.live_running_jobs(db, utc_now() - timedelta(seconds=jobs.STALE_AFTER_SECONDS)) == 0
