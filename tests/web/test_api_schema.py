"""The JSON API's declared shapes: ``/openapi.json`` has a response schema for every participant
and dashboard JSON route, and the response models change nothing in what the services send."""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.routing import APIRoute

from app.services.data import replay
from app.services.participant import AnswerSubmission, hash_token
from app.services.participant.answer_limits import RateLimitedAnswers
from app.services.robot import channel as robot
from app.services.simulation import runs as runs_service
from app.services.simulation.bot import play
from app.services.simulation.runs import RunRequest, create_run
from app.services.studies import monitor
from app.services.studies.catalogue import completion_url, screenout_url
from app.web.app import ROUTERS
from tests.web.login_helpers import log_in_as

NOT_JSON = (
    "text/html",
    "image/svg+xml",
    "image/png",
    "text/csv",
    "text/event-stream",
    "application/zip",
    "application/x-ndjson",
)


def api_routes(client) -> list[tuple[str, str]]:
    """(method, path) of every route of the app: those of its routers and its own."""
    routes = [route for router in ROUTERS for route in router.routes] + list(client.app.routes)
    found = [
        (method, route.path)
        for route in routes
        if isinstance(route, APIRoute) and route.include_in_schema
        for method in route.methods
    ]
    spec = client.get("/openapi.json").json()
    assert len(found) == sum(len(operations) for operations in spec["paths"].values())  # none missed
    return found


def success_response(spec: dict[str, Any], method: str, path: str) -> dict[str, Any]:
    responses = spec["paths"][path][method.lower()]["responses"]
    assert "200" in responses or "201" in responses or "303" in responses, (method, path, list(responses))
    return responses.get("200") or responses.get("201") or responses["303"]


def test_every_json_route_has_a_response_schema_and_every_other_one_names_its_media_type(client):
    spec = client.get("/openapi.json").json()
    json_routes = []
    for method, path in api_routes(client):
        content = success_response(spec, method, path).get("content", {})
        if "application/json" in content:
            json_routes.append(path)
            schema = content["application/json"]["schema"]
            assert "$ref" in schema, (method, path, schema)  # a named model, not an open object
            name = schema["$ref"].rsplit("/", 1)[-1]
            assert spec["components"]["schemas"][name].get("properties"), (method, path, name)
        else:
            assert content == {} or set(content) <= set(NOT_JSON), (method, path, content)
            assert content or method == "POST", (method, path)  # no body only for redirecting posts
    participant = {p for p in json_routes if p.startswith("/api/sessions/{token}")}
    dashboard = {p for p in json_routes if p.startswith("/dashboard/")}
    protocol = {
        f"/api/sessions/{{token}}/{page}" for page in ("protocol", "consent", "pages", "practice", "questionnaire")
    }
    assert (
        participant
        == {"/api/sessions/{token}", "/api/sessions/{token}/answers", "/api/sessions/{token}/show-me"} | protocol
    )
    assert {"/dashboard/api/studies/{study_id}/monitor", "/dashboard/api/simulations/{run_id}"} <= dashboard
    assert {"/dashboard/api/sessions/{session_id}/timeline", "/dashboard/api/sessions/{session_id}/policy"} <= dashboard


def test_error_statuses_are_documented_with_the_one_line_body(client):
    spec = client.get("/openapi.json").json()
    for method, path in api_routes(client):
        for status, response in spec["paths"][path][method.lower()]["responses"].items():
            if status.startswith("4") or status.startswith("5"):
                schema = response["content"]["application/json"]["schema"]
                assert schema.get("$ref", "").endswith(("/ErrorBody", "/HTTPValidationError")), (path, status)


def same_json(sent: Any, expected: Any, where: str = "$") -> None:
    """``sent`` equals ``expected`` with the same JSON type at every place (True is not 1)."""
    assert type(sent) is type(expected), f"{where}: {type(sent).__name__} != {type(expected).__name__}"
    if isinstance(expected, dict):
        assert list(sent) == list(expected) or set(sent) == set(expected), f"{where}: {set(sent) ^ set(expected)}"
        for key in expected:
            same_json(sent[key], expected[key], f"{where}.{key}")
    elif isinstance(expected, list):
        assert len(sent) == len(expected), where
        for index, (mine, theirs) in enumerate(zip(sent, expected, strict=True)):
            same_json(mine, theirs, f"{where}[{index}]")
    else:
        assert sent == expected, where


def as_json(value: Any) -> Any:
    """What json.dumps/loads makes of a service's dict (tuples become lists, enums strings)."""
    import json

    return json.loads(json.dumps(value))


def state_from_service(manager, token: str) -> dict[str, Any]:
    return as_json(as_the_route_sends_it(manager, token, manager.state(token)))


def as_the_route_sends_it(manager, token, state):
    """The service's state with what the participant routes add: the completion and screen-out
    URLs and the robot's fields (app/web/participant.py)."""
    state["completion_url"] = completion_url(manager.session_factory, token, state)
    state["screenout_url"] = screenout_url(manager.session_factory, token, state)
    return robot.with_robot(manager.session_factory, hash_token(token), state)


def test_the_participant_responses_are_the_services_dicts_unchanged(manager, client):
    manager.rate_limit = RateLimitedAnswers(per_second=1000.0, burst=1000)  # every answer is sent twice at once
    token, _ = manager.create_session(algorithm="jpal-ha", seed=3, answer_check="accept")
    api = f"/api/sessions/{token}"
    same_json(client.get(api).json(), state_from_service(manager, token))
    replies = []
    while True:
        state = client.get(api).json()
        if state["query"] is None or len(replies) >= 40:
            break
        query = state["query"]
        body = {"seq": query["seq"], "kind": query["kind"], "response_ms": 5}
        if query["kind"] in ("pair", "justified_pair", "extra_preference"):
            body["preference"] = "first"
        if query["kind"] in ("justified_pair", "hypothetical"):
            body["warning"] = False
        sent = client.post(f"{api}/answers", json=body).json()
        repeated = manager.submit(token, AnswerSubmission(**body))  # a repeat: the same reply
        as_the_route_sends_it(manager, token, repeated["state"])
        same_json(sent, as_json(repeated))
        replies.append(sent)
    assert any(reply["moves"] for reply in replies)  # "from" and friends were checked
    assert {reply["state"]["query"]["kind"] for reply in replies if reply["state"]["query"]} >= {"episode_gate"}


def test_a_finished_sessions_state_is_the_services_dict_unchanged(manager, client):
    token, _ = manager.create_session(algorithm="parenting", seed=1)
    finished = play(f"http://testserver/s/{token}", client=client)
    assert finished.state["counters"] is not None
    same_json(client.get(f"/api/sessions/{token}").json(), state_from_service(manager, token))


@pytest.fixture
def dashboard_client(client):
    client.headers["X-CSRF-Token"] = log_in_as(client)
    return client


def test_the_dashboard_responses_are_the_services_dicts_unchanged(manager, dashboard_client):
    client, factory = dashboard_client, manager.session_factory
    token, session_id = manager.create_session(algorithm="jpal", seed=2, study_name="shapes")
    play(f"http://testserver/s/{token}", client=client)
    study_id = _study_of(manager, session_id)

    monitor_json = client.get(f"/dashboard/api/studies/{study_id}/monitor").json()
    expected = as_json(monitor.snapshot(factory, study_id))
    monitor_json["generated_at"] = expected["generated_at"]  # read a moment apart
    for sent, row in zip(monitor_json["sessions"], expected["sessions"], strict=True):
        sent["idle_seconds"] = row["idle_seconds"]
    same_json(monitor_json, expected)

    same_json(
        client.get(f"/dashboard/api/sessions/{session_id}/timeline").json(),
        as_json(replay.timeline(factory, session_id)),
    )
    policy = client.get(f"/dashboard/api/sessions/{session_id}/policy", params={"answers": 3}).json()
    same_json(policy, as_json(replay.PolicyReplayer(factory).policy(session_id, 3)))

    run_id = create_run(factory, RunRequest("jpal", trials=2, seed=1), source="cli")
    progress = client.get(f"/dashboard/api/simulations/{run_id}").json()
    same_json(progress, as_json(runs_service.progress_json(runs_service.get_run(factory, run_id))))

    brief = client.post(f"/dashboard/sessions/{session_id}/exclude", headers={"Accept": "application/json"}).json()
    same_json(brief, {"id": session_id, "study_id": study_id, "status": "finished", "excluded": True})


def _study_of(manager, session_id: int) -> int:
    from app.db import sessions as stored_sessions

    with manager.session_factory() as db:
        return stored_sessions.session_by_id(db, session_id).study_id
