"""Roles, study owners and share lists on every dashboard route: each route is walked as each
kind of account. Every dashboard route must be classified in ``POLICY`` (a new route fails the
test until it is), and the statuses follow the documented rules (app.services.accounts.access):

- ``study-read`` / ``session-read``: admin, the owner and accounts it is shared with (viewers
  too) pass; anyone else gets 404 (the study's existence is not revealed);
- ``study-change`` / ``session-change``: as read, but a viewer it is shared with gets 403;
- ``study-share``: the owner and admins pass; others it is shared with get 403, the rest 404;
- ``writer``: admins and experimenters pass, viewers get 403;
- ``admin``: admins only (403);
- ``any``: every logged-in role passes.
"""

from __future__ import annotations

import pytest

from app.services.accounts import access
from app.services.studies import catalogue as studies
from app.services.studies import form as study_form
from app.services.studies.form import StudyForm
from tests.web.login_helpers import create_experimenter, mount_test_login
from tests.web.test_security import api_routes

POLICY = {
    ("GET", "/dashboard"): "any",
    ("GET", "/dashboard/studies/new"): "writer",
    ("POST", "/dashboard/studies/new"): "writer",
    ("GET", "/dashboard/studies/{study_id}"): "study-read",
    ("POST", "/dashboard/studies/{study_id}/links"): "study-change",
    ("POST", "/dashboard/studies/{study_id}/shares"): "study-share",
    ("POST", "/dashboard/studies/{study_id}/entry-state"): "study-change",
    ("GET", "/dashboard/studies/{study_id}/edit"): "study-change",
    ("POST", "/dashboard/studies/{study_id}/edit"): "study-change",
    ("POST", "/dashboard/studies/{study_id}/preview"): "study-change",
    ("POST", "/dashboard/studies/{study_id}/previews/delete"): "study-change",
    ("POST", "/dashboard/api/protocol/check"): "writer",
    ("GET", "/dashboard/api/seeds"): "writer",
    ("GET", "/dashboard/api/studies/{study_id}/monitor"): "study-read",
    ("GET", "/dashboard/api/studies/{study_id}/monitor/stream"): "study-read",
    ("POST", "/dashboard/sessions/{session_id}/exclude"): "session-change",
    ("POST", "/dashboard/sessions/{session_id}/include"): "session-change",
    ("POST", "/dashboard/sessions/{session_id}/abandon"): "session-change",
    ("GET", "/dashboard/sessions/{session_id}/replay"): "session-read",
    ("POST", "/dashboard/sessions/{session_id}/robot-key"): "session-change",
    ("POST", "/dashboard/sessions/{session_id}/access-link"): "session-change",
    ("POST", "/dashboard/sessions/{session_id}/show-me"): "session-change",
    ("GET", "/dashboard/studies/{study_id}/export/bundle.zip"): "study-read",
    ("GET", "/dashboard/export/bundle.zip"): "admin",
    ("GET", "/dashboard/studies/{study_id}/export/preferences.jsonl"): "study-read",
    ("GET", "/dashboard/studies/{study_id}/analysis/tables/{name}.csv"): "study-read",
    ("GET", "/dashboard/analysis/tables/{name}.csv"): "any",
    ("GET", "/dashboard/api/sessions/{session_id}/timeline"): "session-read",
    ("GET", "/dashboard/api/sessions/{session_id}/policy"): "session-read",
    ("GET", "/dashboard/studies/{study_id}/export/{name}.csv"): "study-read",
    ("GET", "/dashboard/export/{name}.csv"): "admin",
    ("GET", "/dashboard/studies/{study_id}/analysis"): "study-read",
    ("GET", "/dashboard/studies/{study_id}/analysis/plots/{name}.svg"): "study-read",
    ("GET", "/dashboard/studies/{study_id}/analysis/human-model.json"): "study-read",
    ("POST", "/dashboard/studies/{study_id}/quality-thresholds"): "study-change",
    ("GET", "/dashboard/simulations"): "any",
    ("POST", "/dashboard/simulations"): "writer",
    ("GET", "/dashboard/api/simulations/{run_id}"): "any",
    ("GET", "/dashboard/simulations/{run_id}"): "any",
    ("GET", "/dashboard/simulations/{run_id}/plots/{name}.svg"): "any",
    ("GET", "/dashboard/analysis"): "any",
    ("GET", "/dashboard/analysis/plots/{name}.svg"): "any",
    ("GET", "/dashboard/plans"): "writer",
    ("POST", "/dashboard/plans"): "writer",
    ("GET", "/dashboard/plans/{plan_id}"): "plan-owner",
    ("GET", "/dashboard/plans/{plan_id}/plot.png"): "plan-owner",
    ("GET", "/dashboard/api/plans/{plan_id}"): "plan-owner",
    ("POST", "/dashboard/plans/{plan_id}/stop"): "plan-owner",
}

# account -> (role, shared with it)
ACCOUNTS = {
    "admin": ("admin", False),
    "owner": ("experimenter", False),
    "shared-experimenter": ("experimenter", True),
    "other-experimenter": ("experimenter", False),
    "shared-viewer": ("viewer", True),
    "other-viewer": ("viewer", False),
}


def expected(policy: str, account: str) -> str:
    """'pass', '403' or '404' for the account on a route with this policy."""
    role, shared = ACCOUNTS[account]
    sees = role == "admin" or account == "owner" or shared
    if policy in ("study-read", "session-read"):
        return "pass" if sees else "404"
    if policy in ("study-change", "session-change"):
        if not sees:
            return "404"
        return "403" if role == "viewer" else "pass"
    if policy == "study-share":
        if not sees:
            return "404"
        return "pass" if role == "admin" or account == "owner" else "403"
    if policy == "writer":
        return "403" if role == "viewer" else "pass"
    if policy == "admin":
        return "pass" if role == "admin" else "403"
    if policy == "plan-owner":  # a plan is its starter's (and the admins'); to the others it does not exist
        return "pass" if role == "admin" or account == "owner" else "404"
    assert policy == "any"
    return "pass"


def outcome(status: int) -> str:
    if status in (403, 404):
        return str(status)
    assert status not in (401, 500), status
    return "pass"


def dashboard_routes(app) -> list[tuple[str, str]]:
    found = []
    for path, methods in api_routes(app.routes):
        if path.startswith("/dashboard"):
            found += [(method, path) for method in sorted(methods - {"HEAD"})]
    return found


@pytest.fixture
def lab(client, manager):
    """The accounts, one study owned by ``owner`` with one session, shared with the two shared ones."""
    app = client.app
    mount_test_login(app)
    ids = {name: create_experimenter(app, name, role).id for name, (role, _shared) in ACCOUNTS.items()}
    design, count = study_form.validate_study(StudyForm(name="owned", algorithms=["jpal-ha"], links="1"))
    study_id, links = studies.create_study(
        manager.session_factory, design, count, "http://testserver", owner_id=ids["owner"]
    )
    for name, (_role, shared) in ACCOUNTS.items():
        if shared:
            access.share(manager.session_factory, study_id, name)
    from app.services.simulation import runs as simulation_runs

    run = simulation_runs.parse_dashboard_form("jpal-ha", "conservative", "1", "0", "")
    assert simulation_runs.create_run(manager.session_factory, run, "cli") == 1  # the {run_id} of the routes
    _finished_plan(manager, ids["owner"])  # the {plan_id} of the routes
    token = links[0].url.rsplit("/", 1)[1]
    manager.state(token)  # the session exists and is running
    with manager.session_factory() as db:
        from app.db.models import ParticipantSession

        session_id = db.query(ParticipantSession.id).filter_by(study_id=study_id).scalar()
    return ids, study_id, session_id


def _finished_plan(manager, owner_id: int) -> None:
    from app.db.models import PlanJob
    from app.services.planning import jobs, plan_form

    parsed = plan_form.parse_plan_form(
        plan_form.PlanForm(algorithms=("jpal", "jpal-ha"), counters=("deaths",)), None, "oracle"
    )
    with manager.session_factory() as db, db.begin():
        job = PlanJob(experimenter_id=owner_id, request=jobs.request_json(parsed), owner="test", status="finished")
        job.plot_png = b"\x89PNG\r\n\x1a\n"
        db.add(job)
        db.flush()
        assert job.id == 1


def fill(path: str, study_id: int, session_id: int) -> str:
    path = path.replace("{study_id}", str(study_id)).replace("{session_id}", str(session_id))
    path = path.replace("{run_id}", "1").replace("{plan_id}", "1")
    path = path.replace("/export/{name}.csv", "/export/sessions.csv")
    path = path.replace("/tables/{name}.csv", "/tables/summary.csv")  # every analysis page has this table
    return path.replace("{name}", "deaths")  # a metric plot: every plot route has it


def test_every_dashboard_route_is_classified(client):
    assert set(dashboard_routes(client.app)) == set(POLICY)


@pytest.mark.parametrize("account", list(ACCOUNTS))
def test_every_dashboard_route_as_each_role(client, lab, account):
    ids, study_id, session_id = lab
    csrf = client.get("/__test_login", params={"experimenter_id": ids[account]}).json()["csrf"]
    wrong = []
    for method, template in dashboard_routes(client.app):
        path = fill(template, study_id, session_id)
        if path.endswith("/monitor/stream"):
            continue  # the same check as the monitor JSON, before the stream starts (below)
        response = client.request(method, path, headers={"X-CSRF-Token": csrf, "Accept": "application/json"})
        want = expected(POLICY[(method, template)], account)
        if outcome(response.status_code) != want:
            wrong.append((method, path, response.status_code, want))
    assert wrong == []


def test_the_monitor_stream_is_checked_before_it_streams(client, lab):
    ids, study_id, _ = lab
    client.get("/__test_login", params={"experimenter_id": ids["other-viewer"]})
    assert client.get(f"/dashboard/api/studies/{study_id}/monitor/stream").status_code == 404


def test_the_index_lists_only_the_studies_an_account_may_read(client, lab, manager):
    ids, _study_id, _ = lab
    manager.create_session(study_name="made by the cli")  # no owner: admins only
    seen = {}
    for account in ("admin", "owner", "shared-viewer", "other-experimenter"):
        client.get("/__test_login", params={"experimenter_id": ids[account]})
        page = client.get("/dashboard").text
        seen[account] = ("owned" in page, "made by the cli" in page)
    assert seen == {
        "admin": (True, True),
        "owner": (True, False),
        "shared-viewer": (True, False),
        "other-experimenter": (False, False),
    }


def test_a_study_created_on_the_dashboard_is_owned_by_its_creator(client, lab, manager):
    ids, _, _ = lab
    csrf = client.get("/__test_login", params={"experimenter_id": ids["other-experimenter"]}).json()["csrf"]
    form = {"csrf_token": csrf, "name": "mine", "algorithms": "jpal", "links": "1"}
    assert client.post("/dashboard/studies/new", data=form).status_code == 201
    from app.db.models import Study

    with manager.session_factory() as db:
        assert db.query(Study.owner_id).filter_by(name="mine").scalar() == ids["other-experimenter"]


def test_the_owner_shares_a_study_on_its_page_and_the_share_takes_effect(client, lab):
    ids, study_id, _ = lab
    csrf = client.get("/__test_login", params={"experimenter_id": ids["owner"]}).json()["csrf"]
    form = {"csrf_token": csrf, "username": "other-viewer", "action": "share"}
    assert client.post(f"/dashboard/studies/{study_id}/shares", data=form, follow_redirects=False).status_code == 303
    assert "other-viewer" in client.get(f"/dashboard/studies/{study_id}").text
    unknown = client.post(
        f"/dashboard/studies/{study_id}/shares", data={**form, "username": "nobody"}, follow_redirects=False
    )
    assert unknown.status_code == 303 and "account" not in unknown.text  # as for a known name: no account list
    assert "nobody" not in client.get(f"/dashboard/studies/{study_id}").text
    client.get("/__test_login", params={"experimenter_id": ids["other-viewer"]})
    assert client.get(f"/dashboard/api/studies/{study_id}/monitor").status_code == 200
