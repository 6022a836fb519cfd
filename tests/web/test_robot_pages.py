"""The robot's dashboard pieces (docs/robot.md): the robot key button and the robot time table."""

from __future__ import annotations

import re

from app.db import sessions as repository
from app.services.robot import channel as robot
from tests.services.test_robot import ack_all, answer_until_moves
from tests.web.login_helpers import log_in_as


def test_the_analysis_page_shows_robot_time_per_session(client, manager):
    log_in_as(client)
    token, session_id = manager.create_session(study_name="robots", seed=3)
    robot.new_robot_key(manager.session_factory, session_id)
    answer_until_moves(manager, token)
    stream = ack_all(manager, session_id)
    with manager.session_factory() as db:
        study_id = repository.session_by_id(db, session_id).study_id
    [row] = robot.robot_times(manager.session_factory, study_id)
    assert row.commands == len(stream) and row.robot_s == 5 * len(stream) / 1000 and row.move_median_ms == 5
    page = client.get(f"/dashboard/studies/{study_id}/analysis")
    assert page.status_code == 200 and "Robot time per session" in page.text
    assert re.search(rf'<td class="num">{session_id}</td><td>jpal-ha</td>', page.text)


def test_the_robot_key_button_shows_a_working_key_once(client, manager):
    csrf = log_in_as(client)
    _, session_id = manager.create_session(study_name="robots", seed=3)
    page = client.post(f"/dashboard/sessions/{session_id}/robot-key", data={"csrf_token": csrf})
    assert page.status_code == 200 and page.headers["cache-control"] == "no-store"
    key = re.search(r'value="(robot-[A-Za-z0-9_-]+)"', page.text).group(1)
    assert robot.connect(manager.session_factory, key, 0).session_id == session_id
    assert client.post(f"/dashboard/sessions/{session_id}/robot-key").status_code == 403  # no CSRF token
    missing = client.post("/dashboard/sessions/99999/robot-key", data={"csrf_token": csrf})
    assert missing.status_code == 404 and "no session has id 99999" in missing.text


def test_the_robot_key_page_builds_its_address_from_the_base_url_not_the_host_header(client, manager):
    csrf = log_in_as(client)
    _, session_id = manager.create_session(study_name="robots", seed=3)
    page = client.post(
        f"/dashboard/sessions/{session_id}/robot-key", data={"csrf_token": csrf}, headers={"Host": "evil.example"}
    )
    assert page.status_code == 200
    assert "evil.example" not in page.text
    assert "ws://testserver/api/robot" in page.text  # the client fixture's JPAL_BASE_URL, http://testserver


def test_the_replays_show_me_returns_the_walk_and_logs_it_for_the_robot(client, manager):
    from app.services.simulation.bot import play

    csrf = log_in_as(client)
    token, session_id = manager.create_session(study_name="robots", algorithm="parenting", seed=3)
    refused = client.post(f"/dashboard/sessions/{session_id}/show-me", headers={"X-CSRF-Token": csrf})
    assert refused.status_code == 409 and "not finished" in refused.json()["detail"]
    play(f"http://testserver/s/{token}", client=client)
    replay = client.get(f"/dashboard/sessions/{session_id}/replay")
    assert 'id="replay-show-me"' in replay.text
    reply = client.post(f"/dashboard/sessions/{session_id}/show-me", headers={"X-CSRF-Token": csrf})
    assert reply.status_code == 200
    stream = robot.command_stream(manager.session_factory, session_id)
    assert stream[-1]["command"] == "greedy_walk" and stream[-1]["moves"] == reply.json()["moves"]
