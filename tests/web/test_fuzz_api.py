"""Property-based fuzzing of the JSON API from its own OpenAPI schema (schemathesis).

Every operation of the participant API and of the dashboard's JSON API gets generated requests
(valid and invalid ones) against a real migrated SQLite database holding one study with one
session; path parameters are sometimes replaced by that session's token / ids so that existing
resources are reached too. No response may be a 5xx, and every one must be declared in the schema
(status code, content type, body). The dashboard API is fuzzed logged in and logged out.
"""

from __future__ import annotations

import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from tests.web.login_helpers import log_in_as

CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]
# The monitor stream never ends while the study exists: it is tested by hand in test_dashboard.py.
# The seed search simulates up to 20 trials per request by design: its bounds are tested by hand
# in tests/web/test_entry.py.
FUZZED_PATHS = r"^/api/|^/dashboard/api/(?!studies/\{study_id\}/monitor/stream|seeds)"
OPERATIONS = {
    "GET /api/sessions/{token}",
    "POST /api/sessions/{token}/answers",
    "POST /api/sessions/{token}/show-me",  # docs/robot.md
    "GET /api/sessions/{token}/protocol",  # docs/study-protocol.md
    "POST /api/sessions/{token}/consent",
    "POST /api/sessions/{token}/pages",
    "POST /api/sessions/{token}/practice",
    "POST /api/sessions/{token}/questionnaire",
    "GET /dashboard/api/studies/{study_id}/monitor",
    "GET /dashboard/api/sessions/{session_id}/timeline",
    "GET /dashboard/api/sessions/{session_id}/policy",
    "GET /dashboard/api/simulations/{run_id}",
    "GET /dashboard/api/plans/{plan_id}",  # docs/planning.md
    "POST /dashboard/api/protocol/check",  # the study form's protocol check
}
FUZZ_SETTINGS = settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=list(HealthCheck),
    database=None,
)


def _schema_for(client, manager) -> schemathesis.BaseSchema:
    """The app's schema, restricted to the JSON API, whose path parameters sometimes name real rows."""
    token, session_id = manager.create_session(algorithm="jpal-ha", seed=5, study_name="fuzz")
    existing = {"token": token, "session_id": session_id, "study_id": 1}
    schema = schemathesis.openapi.from_asgi("/openapi.json", client.app).include(path_regex=FUZZED_PATHS)

    @schema.hook
    def flatmap_path_parameters(_context, path_parameters):
        if not path_parameters:  # a route without path parameters
            return st.just(path_parameters)
        real = {**path_parameters, **{k: v for k, v in existing.items() if k in path_parameters}}
        return st.sampled_from([path_parameters, real])

    return schema


def _fuzz(operation, client, statuses: set[int]) -> None:
    """Generated cases of one operation through the app (with ``client``'s cookies); adds the statuses seen."""

    @given(case=operation.as_strategy())
    @FUZZ_SETTINGS
    def check(case: schemathesis.Case) -> None:
        response = case.call(cookies=dict(client.cookies))
        statuses.add(response.status_code)
        case.validate_response(response, checks=CHECKS)

    check()


def _fuzz_every_operation(schema: schemathesis.BaseSchema, client, subtests) -> dict[str, set[int]]:
    """Fuzz every operation of ``schema`` (one subtest each); the statuses seen per operation."""
    seen: dict[str, set[int]] = {}
    for result in schema.get_all_operations():
        operation = result.ok()
        with subtests.test(msg=operation.label):
            _fuzz(operation, client, seen.setdefault(operation.label, set()))
    return seen


def test_the_api_logged_out_never_fails_and_matches_its_schema(client, manager, subtests):
    seen = _fuzz_every_operation(_schema_for(client, manager), client, subtests)
    assert set(seen) == OPERATIONS
    assert 200 in seen["GET /api/sessions/{token}"]  # the real token was reached
    assert all(statuses == {401} for label, statuses in seen.items() if "/dashboard/" in label)


def test_the_api_logged_in_never_fails_and_matches_its_schema(client, manager, subtests):
    log_in_as(client)
    seen = _fuzz_every_operation(_schema_for(client, manager), client, subtests)
    assert set(seen) == OPERATIONS
    for label in ("GET /dashboard/api/studies/{study_id}/monitor", "GET /dashboard/api/sessions/{session_id}/timeline"):
        assert {200, 404} <= seen[label], label  # real and unknown ids were both reached
