"""The planning pages (app/web/planning.py) through TestClient: the form for the roles that may
create studies, a bad field a 422 page naming it (nothing started), a study the account may not
read refused as one that does not exist, and a tiny plan run in the background to its table and
plot, polled through the JSON status; a second plan while it runs is a 409; another account's
plan is a 404."""

from __future__ import annotations

import json
import time

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import func, select

from app.config import Settings
from app.db.engine import make_engine, make_session_factory
from app.db.models import PlanJob, Study
from app.services.participant import SessionManager
from app.web.app import create_app
from tests.web.login_helpers import log_in_as

GOOD = {
    "algorithms": ["parenting", "jpal-ha"],
    "counters": ["deaths"],
    "human": "oracle",
    "setting": "conservative",
    "answer_check": "accept",
    "sizes": "2,4",
    "alpha": "0.05",
    "target": "0.8",
    "pool_trials": "3",
    "studies": "20",
    "rate": "",
    "seed": "0",
}


@pytest.fixture
def second_worker(database_url, tmp_path):
    """Another server process's app on the same database (as ``jpal serve --workers 2``)."""
    engine = make_engine(database_url)
    settings = Settings(data_dir=tmp_path, base_url="http://testserver")  # the same cookie secret
    with TestClient(create_app(settings, SessionManager(make_session_factory(engine)))) as other:
        yield other
    engine.dispose()


def jobs_count(manager) -> int:
    with manager.session_factory() as db:
        return db.scalar(select(func.count()).select_from(PlanJob))


def test_the_pages_need_a_login(client):
    assert client.get("/dashboard/plans", follow_redirects=False).headers["location"] == "/login?next=/dashboard/plans"
    assert client.get("/dashboard/api/plans/1").status_code == 401


def test_the_form_is_linked_from_the_navigation_and_refused_to_a_viewer(client):
    log_in_as(client, "writer", role="experimenter")
    page = client.get("/dashboard")
    assert 'href="/dashboard/plans"' in page.text
    form = client.get("/dashboard/plans")
    assert form.status_code == 200 and "Start the plan" in form.text
    csrf = log_in_as(client, "reader", role="viewer")
    assert client.get("/dashboard/plans").status_code == 403
    assert client.post("/dashboard/plans", data={**GOOD, "csrf_token": csrf}).status_code == 403


def test_starting_needs_the_csrf_token(client, manager):
    log_in_as(client, role="experimenter")
    assert client.post("/dashboard/plans", data=GOOD).status_code == 403
    assert jobs_count(manager) == 0


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"algorithms": ["jpal-ha"]}, "algorithms: choose at least two algorithms"),
        ({"algorithms": ["jpal-ha", "q-learning"]}, "algorithms: &#39;q-learning&#39; is not one of"),
        ({"counters": ["kills"]}, "counters: &#39;kills&#39; is not one of"),
        ({"sizes": "1,8"}, "sizes: must be within [2, 10000]"),
        ({"alpha": "0"}, "alpha: must be within (0, 1)"),
        ({"pool_trials": "lots"}, "pool_trials: &#39;lots&#39; is not a whole number"),
        ({"studies": "50000"}, "studies: must be within [1, 20000]"),
        ({"human": "ghost"}, "human: must be one of oracle, study, json"),
        (
            {"human": "json", "model_json": '{"format": "jpal-human-model", "version": 2}'},
            "model_json: human model version 2",
        ),
        ({"human": "study", "study_id": "x"}, "study_id: choose a study"),
        ({"human": "study", "study_id": "424242"}, "study_id: no study has id 424242"),
    ],
)
def test_a_bad_field_is_a_422_page_naming_it_and_starts_nothing(client, manager, changes, message):
    csrf = log_in_as(client, role="experimenter")
    response = client.post("/dashboard/plans", data={**GOOD, **changes, "csrf_token": csrf})
    assert response.status_code == 422
    assert message in response.text
    assert jobs_count(manager) == 0


def test_an_uploaded_model_file_is_validated(client, manager):
    csrf = log_in_as(client, role="experimenter")
    bad = json.dumps({"format": "jpal-human-model", "version": 1, "kinds": {"pair": {"departures": {"x": 0.1}}}})
    response = client.post(
        "/dashboard/plans",
        data={**GOOD, "human": "json", "csrf_token": csrf},
        files={"model_file": ("model.json", bad.encode(), "application/json")},
    )
    assert response.status_code == 422 and "model_json: pair: unknown departure &#39;x&#39;" in response.text
    assert jobs_count(manager) == 0


def test_a_study_the_account_may_not_read_is_refused_as_one_that_does_not_exist(client, manager):
    with manager.session_factory() as db, db.begin():
        study = Study(name="someone else's")
        db.add(study)
        db.flush()
        study_id = study.id
    csrf = log_in_as(client, role="experimenter")  # owns nothing, shares nothing
    response = client.post(
        "/dashboard/plans", data={**GOOD, "human": "study", "study_id": str(study_id), "csrf_token": csrf}
    )
    assert response.status_code == 422 and f"study_id: no study has id {study_id}" in response.text


def _wait_until_ended(client, plan_id: int, seconds: float = 600) -> dict:
    deadline = time.monotonic() + seconds
    seen = []
    while time.monotonic() < deadline:
        status = client.get(f"/dashboard/api/plans/{plan_id}").json()
        seen.append(status)
        if status["status"] != "running":
            return {"last": status, "seen": seen}
        time.sleep(0.2)
    raise AssertionError(f"plan {plan_id} still running after {seconds} s: {seen[-1]}")


@pytest.mark.subprocess  # the plan runs in a spawned child process
def test_a_tiny_plan_runs_in_the_background_to_its_table_and_plot(client, manager):
    csrf = log_in_as(client, role="experimenter")
    started = client.post(
        "/dashboard/plans",
        data={**GOOD, "rate": "15", "csrf_token": csrf},
        follow_redirects=False,
    )
    assert started.status_code == 303, started.text
    plan_id = int(started.headers["location"].rsplit("/", 1)[1])
    busy = client.post("/dashboard/plans", data={**GOOD, "csrf_token": csrf})
    assert busy.status_code == 409 and "1 plan is already running" in busy.text
    running = client.get(f"/dashboard/plans/{plan_id}")
    assert running.status_code == 200 and "data-plan-progress" in running.text and "Power per size" not in running.text
    ended = _wait_until_ended(client, plan_id)
    assert ended["last"]["status"] == "finished", ended["last"]
    stages = [s["stage"] for s in ended["seen"] if s["stage"]]
    assert stages == sorted(stages, key=["pool parenting", "pool jpal-ha", "studies"].index)  # in order
    page = client.get(f"/dashboard/plans/{plan_id}")
    assert "Power per size" in page.text and "perfect oracle" in page.text
    assert page.text.count("parenting vs jpal-ha</td>") == 2  # one row per size
    assert "Cost of the compared arms" not in page.text  # the oracle has no response times: no minutes
    plot = client.get(f"/dashboard/plans/{plan_id}/plot.png")
    assert plot.status_code == 200 and plot.headers["content-type"] == "image/png" and plot.content[:4] == b"\x89PNG"
    log_in_as(client, "another", role="experimenter")
    assert client.get(f"/dashboard/api/plans/{plan_id}").status_code == 404
    assert client.get(f"/dashboard/plans/{plan_id}").status_code == 404
    assert client.get(f"/dashboard/plans/{plan_id}/plot.png").status_code == 404


@pytest.mark.subprocess  # the plan runs in a spawned child process
def test_a_running_plan_can_be_stopped_from_another_worker_and_frees_its_place(client, second_worker):
    csrf = log_in_as(client, role="experimenter")
    long_plan = {**GOOD, "pool_trials": "2000", "csrf_token": csrf}  # hours: it must be stopped
    started = client.post("/dashboard/plans", data=long_plan, follow_redirects=False)
    assert started.status_code == 303, started.text
    plan_id = int(started.headers["location"].rsplit("/", 1)[1])
    assert "Stop this plan" in client.get(f"/dashboard/plans/{plan_id}").text
    log_in_as(client, "another", role="experimenter")  # a new login: the old CSRF token is refused
    assert client.post(f"/dashboard/plans/{plan_id}/stop", headers={"X-CSRF-Token": csrf}).status_code == 403
    other = log_in_as(client, "another again", role="experimenter")
    assert client.post(f"/dashboard/plans/{plan_id}/stop", headers={"X-CSRF-Token": other}).status_code == 404
    admin = log_in_as(client, "admin", role="admin")
    second_worker.cookies = client.cookies  # the same browser, answered by another server process
    assert second_worker.get(f"/dashboard/api/plans/{plan_id}").json()["status"] == "running"
    stopped = second_worker.post(f"/dashboard/plans/{plan_id}/stop", headers={"X-CSRF-Token": admin})
    assert stopped.status_code == 200 and "stopped by admin" in stopped.text
    status = client.get(f"/dashboard/api/plans/{plan_id}").json()
    assert status["status"] == "failed" and status["error"] == "stopped by admin"
    runner = client.app.state.plan_runner
    runner.wait(plan_id, timeout=60)  # the process running it noticed at its next write and ended it
    assert plan_id not in runner.following()
    again = client.post("/dashboard/plans", data={**long_plan, "csrf_token": admin}, follow_redirects=False)
    assert again.status_code == 303  # the place is free
    client.post(again.headers["location"] + "/stop", headers={"X-CSRF-Token": admin})
    runner.wait(int(again.headers["location"].rsplit("/", 1)[1]), timeout=60)
