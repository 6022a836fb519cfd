"""The robot in the loop (docs/robot.md) with a real `jpal serve`, `jpal bot` and a fake robot
controller speaking the protocol over a real WebSocket."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC

import httpx
from sqlalchemy import select, text

from app.core.gridworld import GridMap
from app.core.oracle import SimulatedHuman
from app.db.engine import make_engine, make_session_factory
from app.db.models import RobotAck, SessionAnswer
from app.services.participant.wire import answer_to_wire, query_from_json
from app.services.robot import channel as robot
from app.services.studies import monitor
from tests.e2e.fake_robot import FakeRobot, channel_url


@contextmanager
def database(server) -> Iterator:
    engine = make_engine(server.database_url)
    try:
        yield make_session_factory(engine)
    finally:
        engine.dispose()


def robot_link(server, study: str, *options: str) -> tuple[str, str]:
    """(participant link, robot key) from `jpal link --robot`."""
    url, key_line = server.jpal("link", "--study", study, "--robot", *options).strip().split("\n")
    assert key_line.startswith("robot key: ")
    return url, key_line.removeprefix("robot key: ")


def set_study(server, study: str, **columns: object) -> None:
    """The study options as the dashboard's study form stores them (the form is tested apart)."""
    with database(server) as factory, factory() as db, db.begin():
        for name, value in columns.items():
            db.execute(
                text(f"UPDATE studies SET {name} = :value WHERE name = :study"), {"value": value, "study": study}
            )


def session_id_of(factory, url: str) -> int:
    from app.db import sessions as repository
    from app.services.participant import hash_token

    with factory() as db:
        return repository.session_by_token_hash(db, hash_token(url.rsplit("/", 1)[-1])).id


def run_bot(server, url: str) -> dict:
    import json

    return json.loads(server.jpal("bot", url, "--seed", "3"))


def test_every_executed_move_reaches_the_robot_once_and_in_order(server):
    url, key = robot_link(server, "robot-stream", "--seed", "5")
    fake = FakeRobot(channel_url(server.base_url), key).start()
    summary = run_bot(server, url)
    assert summary["status"] == "finished"
    with database(server) as factory:
        session_id = session_id_of(factory, url)
        stream = robot.command_stream(factory, session_id)
        fake.wait_for(lambda f: len(f.acked) == len(stream))
        fake.stop()
        with factory() as db:
            steps = [e.payload for e in _events(db, session_id, "step")]
            acks = db.scalars(select(RobotAck).where(RobotAck.session_id == session_id).order_by(RobotAck.seq)).all()
    assert [c["seq"] for c in fake.received] == list(range(1, len(stream) + 1))
    assert fake.received == [{"type": "command", **c} for c in stream]
    moves = [c for c in fake.received if c["command"] == "move"]
    assert [(m["from"], m["action"], m["to"], m["drowned"], m["goal"]) for m in moves] == [
        (s["from"], s["action"], s["to"], s["drowned"], s["goal"]) for s in steps
    ]
    resets = [c for c in fake.received if c["command"] == "reset"]
    assert len(resets) == summary["counters"]["episodes"] and all(r["to"] == resets[0]["to"] for r in resets)
    walk = fake.received[-1]
    assert walk["command"] == "greedy_walk" and walk["moves"][0]["from"] == walk["from"]
    grid = GridMap.from_ascii(fake.welcome["grid"])
    assert tuple(walk["moves"][-1]["to"]) == grid.goal  # the bot's session found the optimal walk
    assert [a.seq for a in acks] == list(range(1, len(stream) + 1)) and all(a.robot_ms is not None for a in acks)


def _events(db, session_id, event_type):
    from app.db import sessions as repository

    return repository.events_of(db, session_id, event_type)


def test_the_bot_never_answers_before_the_robot_acknowledged_the_moves(server):
    url, key = robot_link(server, "robot-wait", "--seed", "6")
    set_study(server, "robot-wait", robot_wait=True)
    fake = FakeRobot(channel_url(server.base_url), key, delay_s=0.005).start()
    assert run_bot(server, url)["status"] == "finished"
    with database(server) as factory:
        session_id = session_id_of(factory, url)
        stream = robot.command_stream(factory, session_id)
        fake.wait_for(lambda f: len(f.acked) == len(stream))
        fake.stop()
        acked_at = _acked_at(factory, session_id)
        answered_at = _answered_at(factory, session_id)
    assert any(c["command"] == "move" for c in stream)
    for command in stream[:-1]:  # not the greedy walk: no question follows it
        question = command["query_index"] + 1  # the question its answer led to
        if question in answered_at:
            assert acked_at[command["seq"]] <= answered_at[question], command


def _acked_at(factory, session_id):
    with factory() as db:
        rows = db.scalars(select(RobotAck).where(RobotAck.session_id == session_id)).all()
        return {a.seq: _utc(a.acked_at) for a in rows}


def _answered_at(factory, session_id):
    with factory() as db:
        rows = db.scalars(select(SessionAnswer).where(SessionAnswer.session_id == session_id)).all()
        return {a.query_index: _utc(a.received_at) for a in rows}


def _utc(moment):
    return moment if moment.tzinfo else moment.replace(tzinfo=UTC)


def test_a_robot_that_reconnects_resumes_without_a_lost_or_repeated_move(server):
    url, key = robot_link(server, "robot-reconnect", "--seed", "7")
    set_study(server, "robot-reconnect", robot_wait=True)
    channel = channel_url(server.base_url)
    first = FakeRobot(channel, key, delay_s=0.005, stop_after=6).start()
    bot = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "bot", url, "--seed", "3"],
        env=server.env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        first.wait_for(lambda f: f.done >= 6)
        first.stop()
        # offline at once; the session waits from the next move it has to show
        state = _wait_state(server, url, lambda s: s["robot_status"] == "offline" and s["robot_pending"])
        assert state["query"] is None and "not connected" in state["robot_message"]
        time.sleep(0.5)
        assert _state(server, url)["questions_answered"] == state["questions_answered"]  # the bot waits
        second = FakeRobot(channel, key, delay_s=0.005, done=first.done).start()
        _out, err = bot.communicate(timeout=300)
        assert bot.returncode == 0, err
    finally:
        bot.kill()
    assert second.welcome["resume_after"] == 6
    with database(server) as factory:
        session_id = session_id_of(factory, url)
        stream = robot.command_stream(factory, session_id)
        second.wait_for(lambda f: first.done + len(f.acked) == len(stream))
        second.stop()
        acked = sorted(_acked_at(factory, session_id))
    done_by_robot = [seq for seq, _ in first.acked] + [seq for seq, _ in second.acked]
    assert done_by_robot == list(range(1, len(stream) + 1)) == acked
    assert [c["seq"] for c in second.received] == list(range(7, len(stream) + 1))


def _state(server, url):
    token = url.rsplit("/", 1)[-1]
    return httpx.get(f"{server.base_url}/api/sessions/{token}", timeout=60).json()


def _wait_state(server, url, predicate, timeout=30.0):
    deadline = time.monotonic() + timeout
    while True:
        state = _state(server, url)
        if predicate(state):
            return state
        assert time.monotonic() < deadline, state
        time.sleep(0.05)


def _answer(server, url, state):
    token = url.rsplit("/", 1)[-1]
    human = SimulatedHuman(GridMap.from_ascii(state["grid"]["art"]))
    body = state["query"]
    preference, warning = answer_to_wire(human.answer(query_from_json(body)))
    submission = {"seq": body["seq"], "kind": body["kind"], "preference": preference, "warning": warning}
    return httpx.post(
        f"{server.base_url}/api/sessions/{token}/answers", json={**submission, "response_ms": 5}, timeout=60
    )


def test_a_robot_that_does_not_finish_produces_the_timeout_state_message_and_flag(server):
    url, key = robot_link(server, "robot-stuck", "--seed", "8")
    set_study(server, "robot-stuck", robot_wait=True, robot_timeout_s=1)
    fake = FakeRobot(channel_url(server.base_url), key, acks=False).start()
    state = _state(server, url)
    while not state["robot_pending"]:
        reply = _answer(server, url, state)
        assert reply.status_code == 200, reply.text
        state = reply.json()["state"]
    assert state["robot_status"] == "moving" and state["query"] is None and state["robot_message"]
    late = _wait_state(server, url, lambda s: s["robot_status"] == "late", timeout=10)
    assert late["robot_pending"] and "within 1 s" in late["robot_message"]
    pending = late["questions_answered"]
    refused = httpx.post(
        f"{server.base_url}/api/sessions/{url.rsplit('/', 1)[-1]}/answers",
        json={"seq": _seq(server, url), "kind": "pair", "preference": "first", "response_ms": 5},
        timeout=60,
    )
    assert refused.status_code == 409 and "robot" in refused.json()["detail"]
    with database(server) as factory:
        session_id = session_id_of(factory, url)
        study_id = _study_id(factory, session_id)
        row = next(r for r in monitor.snapshot(factory, study_id)["sessions"] if r["id"] == session_id)
        assert row["robot"] == "late"
        fake.stop()
        _wait_state(server, url, lambda s: s["robot_status"] == "offline", timeout=10)
        row = next(r for r in monitor.snapshot(factory, study_id)["sessions"] if r["id"] == session_id)
        assert row["robot"] == "offline"
    assert _state(server, url)["questions_answered"] == pending


def _seq(server, url):
    with database(server) as factory, factory() as db:
        from app.db import sessions as repository
        from app.services.participant import hash_token

        return repository.session_by_token_hash(db, hash_token(url.rsplit("/", 1)[-1])).answers_count


def _study_id(factory, session_id):
    from app.db import sessions as repository

    with factory() as db:
        return repository.session_by_id(db, session_id).study_id


def test_a_wrong_robot_key_is_refused(server):
    import json

    from websockets.sync.client import connect

    with connect(channel_url(server.base_url)) as ws:
        ws.send(json.dumps({"type": "hello", "key": "robot-not-a-key", "done": 0}))
        reply = json.loads(ws.recv(timeout=10))
    assert reply["type"] == "error" and "not valid" in reply["message"]


def test_a_second_controller_on_a_key_is_refused_while_the_first_is_connected(server):
    _url, key = robot_link(server, "robot-twice", "--seed", "7")
    channel = channel_url(server.base_url)
    first = FakeRobot(channel, key).start()
    first.wait_for(lambda f: f.welcome is not None)
    second = FakeRobot(channel, key).start()
    second.wait_for(lambda f: f.error is not None)
    assert "another controller" in second.error["message"] and second.welcome is None
    first.stop()
    deadline = time.monotonic() + 30
    while True:  # the first one's channel is let go once the server has seen it close
        third = FakeRobot(channel, key).start()
        third.wait_for(lambda f: f.welcome is not None or f.error is not None)
        if third.welcome is not None or time.monotonic() > deadline:
            break
        time.sleep(0.5)
    assert third.welcome is not None, third.error
    third.stop()


def test_the_participant_page_says_the_robot_is_moving_until_it_has_acknowledged(server, page):
    url, key = robot_link(server, "robot-page", "--seed", "9")
    set_study(server, "robot-page", robot_wait=True)
    channel = channel_url(server.base_url)
    stuck = FakeRobot(channel, key, acks=False).start()
    state = _state(server, url)
    while not state["robot_pending"]:
        state = _answer(server, url, state).json()["state"]
    page.goto(url)
    page.wait_for_function("() => document.getElementById('question-text').dataset.robot === 'moving'")
    assert page.text_content("#question-text") == "The robot is moving…"
    assert page.evaluate("document.body.dataset.ready") != "1"  # nothing to answer
    stuck.stop()
    acking = FakeRobot(channel, key).start()
    page.wait_for_function("() => document.body.dataset.ready === '1'", timeout=30_000)
    assert int(page.evaluate("document.body.dataset.seq")) == state["questions_answered"] + state["episode"]
    acking.stop()


def test_jpal_robot_with_the_print_driver_drives_a_whole_session(server):
    url, key = robot_link(server, "robot-print", "--seed", "10")
    set_study(server, "robot-print", robot_wait=True)
    controller = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "robot", channel_url(server.base_url), "--driver", "print"],
        env={**server.env, "JPAL_ROBOT_KEY": key},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert run_bot(server, url)["status"] == "finished"
        out, err = controller.communicate(timeout=120)  # it ends after the greedy walk
    finally:
        controller.kill()
    assert controller.returncode == 0, err
    with database(server) as factory:
        stream = robot.command_stream(factory, session_id_of(factory, url))
        acked = sorted(_acked_at(factory, session_id_of(factory, url)))
    lines = [line for line in out.splitlines() if line.startswith("#")]
    assert [int(line.split()[0][1:]) for line in lines] == [c["seq"] for c in stream] == acked
    assert lines[-1].startswith(f"#{len(stream)} greedy walk")


def test_show_me_on_the_completion_page_animates_the_walk_and_drives_the_robot(server, page):
    url, key = robot_link(server, "robot-show", "--seed", "11", "--algorithm", "parenting")
    assert run_bot(server, url)["status"] == "finished"
    fake = FakeRobot(channel_url(server.base_url), key).start()
    fake.wait_for(lambda f: f.received and f.received[-1]["command"] == "greedy_walk")
    page.goto(url)
    page.wait_for_function("() => document.body.dataset.view === 'completion'")
    page.click("#show-me")
    page.wait_for_function("() => document.body.dataset.showMe === 'moving'")
    page.wait_for_function("() => document.body.dataset.showMe === 'done'", timeout=60_000)
    assert page.evaluate("document.body.dataset.view") == "completion"
    fake.wait_for(lambda f: [c["command"] for c in f.received].count("greedy_walk") == 2)
    first, again = [c for c in fake.received if c["command"] == "greedy_walk"]
    assert again["moves"] == first["moves"] and again["seq"] == first["seq"] + 1
    fake.stop()


def _monitor_row(factory, session_id):
    return next(
        r for r in monitor.snapshot(factory, _study_id(factory, session_id))["sessions"] if r["id"] == session_id
    )


def test_a_silent_controller_reads_offline_and_lets_the_key_go_while_jpal_robot_stays_online(server):
    silent_url, silent_key = robot_link(server, "robot-quiet", "--seed", "12")
    pinging_url, pinging_key = robot_link(server, "robot-quiet", "--seed", "13")
    set_study(server, "robot-quiet", robot_wait=True)
    channel = channel_url(server.base_url)
    controller = subprocess.Popen(  # the real controller, idle: no command comes before the first answer
        [sys.executable, "-m", "app.cli", "robot", channel, "--driver", "print"],
        env={**server.env, "JPAL_ROBOT_KEY": pinging_key, "PYTHONUNBUFFERED": "1"},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        silent = FakeRobot(channel, silent_key, silent=True).start()  # hello, then nothing
        silent.wait_for(lambda f: f.welcome is not None)
        _wait_state(server, pinging_url, lambda s: s["robot_status"] == "idle", timeout=120)  # it has connected
        connected = time.monotonic()
        # the silent one's channel is open, but a controller not heard from for 6 s is offline (the
        # deadline is generous for a busy machine); the server closes its channel
        offline = _wait_state(server, silent_url, lambda s: s["robot_status"] == "offline", timeout=60)
        assert not offline["robot_pending"] and offline["query"] is not None  # nothing waits: the session goes on
        silent.wait_for(lambda f: f.closed is not None)
        assert silent.closed == 4408 and "nothing heard" in silent.error["message"]
        with database(server) as factory:
            assert _monitor_row(factory, session_id_of(factory, silent_url))["robot"] == "offline"
            assert _monitor_row(factory, session_id_of(factory, pinging_url))["robot"] == "idle"
        while True:  # jpal robot, pinging, on every look until more than 10 s after it connected
            assert _state(server, pinging_url)["robot_status"] == "idle"
            if time.monotonic() - connected > 12:
                break
            time.sleep(0.5)
        back = FakeRobot(channel, silent_key).start()  # the silent one's key is free again
        back.wait_for(lambda f: f.welcome is not None or f.error is not None)
        assert back.welcome is not None, back.error
        _wait_state(server, silent_url, lambda s: s["robot_status"] == "idle")
        back.stop()
        silent.stop()
    finally:
        controller.kill()
        out, _err = controller.communicate(timeout=30)
    assert out.count("connected to session") == 1 and "reconnecting" not in out  # never let go


DEBRIEF_ONLY = {"pages": {"debrief": True}, "debrief_text": "Thank you! Below the agent walks the way it learned."}


def test_the_completion_page_waits_for_the_robots_greedy_walk_and_never_strands_the_participant(
    server, page, tmp_path, screenshot_dir
):
    import json

    protocol = tmp_path / "debrief.json"
    protocol.write_text(json.dumps(DEBRIEF_ONLY), encoding="utf-8")
    url, key = robot_link(server, "robot-end", "--seed", "14", "--protocol", str(protocol))
    gone_url, gone_key = robot_link(server, "robot-end", "--seed", "15")
    set_study(server, "robot-end", robot_wait=True)
    channel = channel_url(server.base_url)
    # a robot that drives every command but holds the greedy walk until told
    fake = FakeRobot(channel, key, hold={"greedy_walk"}).start()
    assert run_bot(server, url)["status"] == "finished"
    fake.wait_for(lambda f: f.received and f.received[-1]["command"] == "greedy_walk")
    state = _state(server, url)
    assert state["status"] == "finished" and state["robot_pending"] and state["robot_status"] == "moving"
    page.goto(url)
    page.wait_for_function("() => document.body.dataset.robotFinishing === 'moving'")
    assert page.evaluate("document.body.dataset.view") == "training"  # not the completion page yet
    assert "driving the last moves" in page.text_content("#question-text")
    assert not page.is_visible("#completion-code") and page.evaluate("document.body.dataset.debrief") is None
    assert not page.is_visible("#robot-continue")
    page.screenshot(path=str(screenshot_dir / "robot-finishing.png"))
    fake.go.set()  # the robot drives the walk and acknowledges it
    page.wait_for_function("() => document.body.dataset.view === 'completion'", timeout=30_000)
    assert page.evaluate("document.body.dataset.robotFinishing") is None
    assert page.text_content("#completion-code") == state["completion_code"]
    page.wait_for_function("() => document.body.dataset.debrief === 'done'", timeout=60_000)  # the debrief's walk
    fake.stop()

    # a robot that goes away before driving the walk: the page says so and lets the participant go on
    gone = FakeRobot(channel, gone_key, hold={"greedy_walk"}).start()
    assert run_bot(server, gone_url)["status"] == "finished"
    gone.wait_for(lambda f: f.received and f.received[-1]["command"] == "greedy_walk")
    page.goto(gone_url)
    page.wait_for_function("() => document.body.dataset.robotFinishing === 'moving'")
    gone.stop()
    page.wait_for_function("() => document.body.dataset.robotFinishing === 'offline'", timeout=30_000)
    assert "you can continue" in page.text_content("#question-text")
    assert page.evaluate("document.body.dataset.view") == "training"
    page.screenshot(path=str(screenshot_dir / "robot-finishing-offline.png"))
    page.click("#robot-continue")
    page.wait_for_function("() => document.body.dataset.view === 'completion'")
    assert page.text_content("#completion-code") == _state(server, gone_url)["completion_code"]
