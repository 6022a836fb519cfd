"""The robot in the loop's services (docs/robot.md): the command stream derived from the event
log, acknowledgements, waiting, the study options, on a real database."""

from __future__ import annotations

import pytest
from sqlalchemy import select

from app.core.oracle import SimulatedHuman
from app.db.models import ParticipantSession, RobotAck, Study
from app.services.participant import AnswerSubmission, hash_token
from app.services.participant.wire import answer_to_wire, query_from_json
from app.services.robot import channel as robot
from app.services.studies.catalogue import create_study
from app.services.studies.form import StudyForm, StudyValidationError, validate_study


def answer(manager, token, check=None):
    query = manager.state(token)["query"]
    preference, warning = answer_to_wire(SimulatedHuman().answer(query_from_json(query)))
    submission = AnswerSubmission(seq=query["seq"], kind=query["kind"], preference=preference, warning=warning)
    return manager.submit(token, submission, check=check)


def answer_until_moves(manager, token):
    """Answer until an answer makes the agent move; return that reply."""
    while True:
        reply = answer(manager, token)
        if reply["moves"]:
            return reply


def set_study(manager, session_id, **options):
    with manager.session_factory() as db, db.begin():
        study = db.scalar(select(Study).where(Study.name == "demo"))
        for name, value in options.items():
            setattr(study, name, value)


def view(manager, token):
    return robot.with_robot(manager.session_factory, hash_token(token), manager.state(token))


def connected(manager, session_id):
    """A new robot key for the session and a controller connected with it: its channel."""
    key = robot.new_robot_key(manager.session_factory, session_id)
    return robot.connect(manager.session_factory, key, 0).channel


def ack_all(manager, session_id):
    stream = robot.command_stream(manager.session_factory, session_id)
    for command in stream:
        robot.record_ack(manager.session_factory, session_id, command["seq"], command["command"], 5, None)
    return stream


def test_without_a_robot_key_nothing_waits_even_if_the_study_says_so(manager):
    token, session_id = manager.create_session(seed=3)
    set_study(manager, session_id, robot_wait=True)
    answer_until_moves(manager, token)
    state = view(manager, token)
    assert state["robot_status"] == "none" and not state["robot_pending"] and state["query"] is not None


def test_the_next_question_waits_for_the_acknowledgement_of_its_moves(manager):
    token, session_id = manager.create_session(seed=3)
    set_study(manager, session_id, robot_wait=True)
    channel = connected(manager, session_id)
    reply = answer_until_moves(manager, token)
    state = view(manager, token)
    assert state["robot_pending"] and state["robot_status"] == "moving" and state["query"] is None
    assert state["robot_message"] == robot.MOVING_MESSAGE
    seq, answered = manager.state(token)["query"]["seq"], manager.state(token)["questions_answered"]
    with pytest.raises(robot.RobotMoving):
        answer(manager, token, check=robot.AnswerShown(seq))
    assert manager.state(token)["questions_answered"] == answered  # refused before anything was stored
    stream = ack_all(manager, session_id)
    robot.heard_from(manager.session_factory, channel)  # still there (a busy machine took long)
    moves = [c for c in stream if c["command"] == "move"]
    assert [(m["from"], m["to"]) for m in moves[-len(reply["moves"]) :]] == [
        (m["from"], m["to"]) for m in reply["moves"]
    ]
    state = view(manager, token)
    assert state["robot_status"] == "idle" and not state["robot_pending"]
    assert state["query"] == manager.state(token)["query"]
    shown = robot.AnswerShown(seq)
    answer(manager, token, check=shown)
    assert shown.state is not None and shown.state.status == "idle"


def test_a_disconnected_robot_makes_the_session_say_so(manager):
    token, session_id = manager.create_session(seed=3)
    set_study(manager, session_id, robot_wait=True)
    robot.new_robot_key(manager.session_factory, session_id)
    answer_until_moves(manager, token)
    state = view(manager, token)
    assert state["robot_status"] == "offline" and "not connected" in state["robot_message"]


def test_a_robot_that_never_connected_reads_offline_without_holding_the_session(manager):
    token, session_id = manager.create_session(seed=3)
    set_study(manager, session_id, robot_wait=True)
    robot.new_robot_key(manager.session_factory, session_id)
    state = view(manager, token)  # before the first move: nothing to wait for, but no robot either
    assert state["robot_status"] == "offline" and not state["robot_pending"] and state["query"] is not None
    connected(manager, session_id)
    assert view(manager, token)["robot_status"] == "idle"


def test_a_second_controller_on_a_key_is_refused_until_the_first_has_gone(manager):
    _token, session_id = manager.create_session(seed=3)
    key = robot.new_robot_key(manager.session_factory, session_id)
    first = robot.connect(manager.session_factory, key, 0).channel
    with pytest.raises(robot.RobotKeyInUse, match="another controller"):
        robot.connect(manager.session_factory, key, 0)
    robot.release(manager.session_factory, first)  # the first one's channel closed
    assert robot.connect(manager.session_factory, key, 0).session_id == session_id


def test_acknowledgements_come_in_order_and_repeats_are_ignored(manager):
    token, session_id = manager.create_session(seed=3)
    robot.new_robot_key(manager.session_factory, session_id)
    answer_until_moves(manager, token)
    answer_until_moves(manager, token)
    stream = robot.command_stream(manager.session_factory, session_id)
    assert [c["seq"] for c in stream] == list(range(1, len(stream) + 1)) and len(stream) >= 2
    with pytest.raises(robot.RobotAckOutOfOrder):
        robot.record_ack(manager.session_factory, session_id, 2, "move", 5, None)
    assert robot.record_ack(manager.session_factory, session_id, 1, "move", 5, None)
    assert not robot.record_ack(manager.session_factory, session_id, 1, "move", 5, None)


def test_a_reconnecting_controller_resumes_after_what_it_says_it_has_done(manager):
    token, session_id = manager.create_session(seed=3)
    key = robot.new_robot_key(manager.session_factory, session_id)
    for _ in range(3):
        answer_until_moves(manager, token)
    stream = robot.command_stream(manager.session_factory, session_id)
    robot.record_ack(manager.session_factory, session_id, 1, stream[0]["command"], 5, None)
    connection = robot.connect(manager.session_factory, key, done=3)
    assert connection.resume_after == 3 and connection.session_id == session_id
    with manager.session_factory() as db:
        acks = db.scalars(select(RobotAck).where(RobotAck.session_id == session_id).order_by(RobotAck.seq)).all()
    assert [(a.seq, a.robot_ms is None) for a in acks] == [(1, False), (2, True), (3, True)]
    # a controller that says less than the server knows resumes after the server's count (once the
    # first channel has closed: one controller per key)
    robot.release(manager.session_factory, connection.channel)
    assert robot.connect(manager.session_factory, key, done=0).resume_after == 3


def test_a_new_robot_key_replaces_the_old_one(manager):
    _, session_id = manager.create_session(seed=3)
    old = robot.new_robot_key(manager.session_factory, session_id)
    new = robot.new_robot_key(manager.session_factory, session_id)
    assert robot.connect(manager.session_factory, new, 0).session_id == session_id
    with pytest.raises(robot.RobotKeyInvalid):
        robot.connect(manager.session_factory, old, 0)


def test_the_robot_shows_the_position_hides_the_board_of_current_state_questions_only(manager):
    token, session_id = manager.create_session(seed=3)
    set_study(manager, session_id, robot_wait=True, robot_shows_position=True)
    robot.new_robot_key(manager.session_factory, session_id)
    seen = set()
    for _ in range(300):
        ack_all(manager, session_id)
        query = view(manager, token)["query"]
        if query is None:
            break
        current = query["kind"] != "episode_gate" and not query.get("after_the_fact")
        assert query.get("board_hidden", False) is current
        seen.add("current" if current else "after the fact" if query.get("after_the_fact") else query["kind"])
        if {"current", "after the fact"} <= seen:
            break
        answer(manager, token)
    assert {"current", "after the fact"} <= seen


def test_the_study_form_takes_the_robot_options(manager):
    design, _ = validate_study(
        StudyForm(name="robots", robot_wait="on", robot_timeout_s="12", robot_shows_position="on")
    )
    study_id, _ = create_study(manager.session_factory, design, 1, "http://lab.example")
    with manager.session_factory() as db:
        study = db.get(Study, study_id)
        assert (study.robot_wait, study.robot_timeout_s, study.robot_shows_position) == (True, 12, True)
    plain, _ = validate_study(StudyForm(name="plain"))
    assert (plain.robot_wait, plain.robot_timeout_s, plain.robot_shows_position) == (False, 30, False)
    with pytest.raises(StudyValidationError) as error:
        validate_study(StudyForm(name="bad", robot_timeout_s="0"))
    assert "robot_timeout_s" in error.value.errors


def test_the_robot_times_are_exported_per_command(manager, tmp_path):
    import csv

    from app.services.data import export

    token, session_id = manager.create_session(seed=3)
    robot.new_robot_key(manager.session_factory, session_id)
    answer_until_moves(manager, token)
    stream = ack_all(manager, session_id)
    counts = export.export_to_directory(manager.session_factory, tmp_path)
    with (tmp_path / "robot_moves.csv").open(encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    assert counts["robot_moves.csv"] == len(rows) == len(stream)
    assert [(r["session_id"], r["seq"], r["command"], r["robot_ms"]) for r in rows] == [
        (str(session_id), str(c["seq"]), c["command"], "5") for c in stream
    ]


def test_show_me_logs_the_greedy_walk_again_for_the_robot(manager):
    token, session_id = manager.create_session(seed=3, algorithm="parenting")
    with pytest.raises(robot.NothingToShow):
        robot.show_me(manager.session_factory, session_id)
    while manager.state(token)["query"] is not None:
        answer(manager, token)
    moves = robot.show_me_for_token(manager.session_factory, hash_token(token))
    stream = robot.command_stream(manager.session_factory, session_id)
    assert [c["command"] for c in stream[-2:]] == ["greedy_walk", "greedy_walk"]
    assert stream[-1]["moves"] == stream[-2]["moves"] == moves and moves[0]["from"] == stream[-1]["from"]


def test_a_participant_back_through_the_entry_link_waits_for_the_robot_too(manager):
    """A returning participant holds a further token of the same session (app.db.entry): the
    robot's state is found by it as by the session's own."""
    from app.db import entry

    token, session_id = manager.create_session(seed=3)
    set_study(manager, session_id, robot_wait=True)
    connected(manager, session_id)
    with manager.session_factory() as db, db.begin():
        entry.add_access_token(db, session_id, hash_token("came-back"))
    answer_until_moves(manager, token)
    state = view(manager, "came-back")
    assert state["robot_pending"] and state["robot_status"] == "moving" and state["query"] is None
    ack_all(manager, session_id)
    assert view(manager, "came-back")["query"] == manager.state(token)["query"] is not None


def robot_status_at(manager, session_id, seconds_from_now):
    from datetime import timedelta

    from app.db import sessions as stored_sessions
    from app.db.models import utc_now

    with manager.session_factory() as db:
        participant_session = stored_sessions.session_by_id(db, session_id)
        return robot.robot_state(db, participant_session, utc_now() + timedelta(seconds=seconds_from_now))


def last_heard(manager, session_id, seconds_ago):
    """The controller was last heard from ``seconds_ago`` (its channel stays open)."""
    from datetime import timedelta

    from app.db.models import RobotLink, utc_now

    with manager.session_factory() as db, db.begin():
        link = db.scalar(select(RobotLink).where(RobotLink.session_id == session_id))
        link.seen_at = utc_now() - timedelta(seconds=seconds_ago)


def test_only_what_the_controller_says_keeps_it_online(manager):
    token, session_id = manager.create_session(seed=3)
    set_study(manager, session_id, robot_wait=True)
    channel = connected(manager, session_id)
    assert robot_status_at(manager, session_id, 0).status == "idle"
    assert robot_status_at(manager, session_id, robot.OFFLINE_AFTER_S - 1).status == "idle"
    assert robot_status_at(manager, session_id, robot.OFFLINE_AFTER_S + 1).status == "offline"  # open, silent
    robot.heard_from(manager.session_factory, channel)  # a ping
    assert robot_status_at(manager, session_id, robot.OFFLINE_AFTER_S - 1).status == "idle"
    answer_until_moves(manager, token)
    stream = robot.command_stream(manager.session_factory, session_id)
    robot.record_ack(manager.session_factory, session_id, 1, stream[0]["command"], 5, None, channel)  # heard too
    assert robot_status_at(manager, session_id, robot.OFFLINE_AFTER_S - 1).status in ("idle", "moving")


def test_a_silent_channel_frees_the_key_and_cannot_take_it_back(manager):
    _token, session_id = manager.create_session(seed=3)
    set_study(manager, session_id, robot_wait=True)
    key = robot.new_robot_key(manager.session_factory, session_id)
    silent = robot.connect(manager.session_factory, key, 0).channel
    last_heard(manager, session_id, robot.OFFLINE_AFTER_S + 1)
    second = robot.connect(manager.session_factory, key, 0).channel  # the silent one no longer holds it
    with pytest.raises(robot.RobotKeyTakenOver):
        robot.heard_from(manager.session_factory, silent)  # its late ping: the server closes its channel
    with pytest.raises(robot.RobotKeyTakenOver):
        robot.record_ack(manager.session_factory, session_id, 1, "move", 5, None, silent)
    robot.release(manager.session_factory, silent)  # its channel closing does not log out the second
    assert robot_status_at(manager, session_id, 0).status == "idle"
    robot.heard_from(manager.session_factory, second)
    robot.new_robot_key(manager.session_factory, session_id)  # a new key: the old channel is let go
    with pytest.raises(robot.RobotKeyTakenOver):
        robot.heard_from(manager.session_factory, second)


def finish(manager, token, session_id, channel):
    """Answer until the session is finished (the answers go in without the robot check), then
    the robot acknowledges every move and reset; the stream, its greedy walk last and not
    acknowledged."""
    while manager.state(token)["query"] is not None:
        answer(manager, token)
    stream = robot.command_stream(manager.session_factory, session_id)
    for command in stream[:-1]:
        robot.record_ack(manager.session_factory, session_id, command["seq"], command["command"], 5, None, channel)
    return stream


def walk_logged_ago(manager, session_id, seconds):
    from datetime import timedelta

    from app.db.models import SessionEvent, utc_now

    with manager.session_factory() as db, db.begin():
        finished = db.scalar(
            select(SessionEvent).where(SessionEvent.session_id == session_id, SessionEvent.event_type == "finished")
        )
        finished.created_at = utc_now() - timedelta(seconds=seconds)


def test_a_finished_session_waits_until_the_robot_has_driven_the_greedy_walk(manager):
    token, session_id = manager.create_session(seed=3, algorithm="parenting")
    set_study(manager, session_id, robot_wait=True, robot_timeout_s=10)
    channel = connected(manager, session_id)
    stream = finish(manager, token, session_id, channel)
    walk = stream[-1]
    assert walk["command"] == "greedy_walk" and manager.state(token)["status"] == "finished"
    state = view(manager, token)
    assert state["robot_pending"] and state["robot_status"] == "moving"
    assert state["robot_message"] == robot.FINISHING_MESSAGE and state["completion_code"]
    # the walk may take the timeout once per move of it
    allowed_s = 10 * max(1, len(walk["moves"]))
    walk_logged_ago(manager, session_id, allowed_s - 2)
    assert robot_status_at(manager, session_id, 0).status == "moving"
    walk_logged_ago(manager, session_id, allowed_s + 2)
    late = robot_status_at(manager, session_id, 0)
    assert late.status == "late" and late.pending and late.message == robot.FINISHING_LATE_MESSAGE
    # an answer to the finished session is refused as such, not as waiting for the robot
    shown = robot.AnswerShown(manager.state(token)["questions_answered"])
    with manager.session_factory() as db:
        participant_session = db.get(ParticipantSession, session_id)
        shown(db, participant_session, db.get(Study, participant_session.study_id))  # no RobotMoving
    robot.record_ack(manager.session_factory, session_id, walk["seq"], "greedy_walk", 5, None, channel)
    state = view(manager, token)
    assert state["robot_status"] == "idle" and not state["robot_pending"] and state["robot_message"] is None
    robot.release(manager.session_factory, channel)  # jpal robot ends after the walk: nothing is missing
    assert view(manager, token)["robot_status"] == "idle"


def test_a_finished_session_whose_robot_is_gone_lets_the_participant_go_on(manager):
    token, session_id = manager.create_session(seed=3, algorithm="parenting")
    set_study(manager, session_id, robot_wait=True)
    channel = connected(manager, session_id)
    finish(manager, token, session_id, channel)
    robot.release(manager.session_factory, channel)
    state = view(manager, token)
    assert state["robot_pending"] and state["robot_status"] == "offline"
    assert state["robot_message"] == robot.FINISHING_OFFLINE_MESSAGE
