from collections.abc import Iterator
from pathlib import Path

import pytest

from app.db import sessions as stored_sessions
from app.services.data import replay
from app.services.participant import SessionNotFound, rebuild
from app.services.simulation.bot import play
from tests.databases import DataDir, fresh_data_dir

PROJECT_ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture
def played(manager, client) -> int:
    """A finished JPAL-HA session with some refused answers; its live agent stays in the manager."""
    token, session_id = manager.create_session(algorithm="jpal-ha", seed=3)
    play(f"http://testserver/s/{token}", client=client, mistakes=0.1, seed=1)
    return session_id


def probabilities_of(agent) -> list[list[float]]:
    return [agent.policy.probabilities(p).tolist() for p in agent.grid.free_positions()]


def test_the_timeline_has_one_frame_per_event_in_order(manager, played):
    story = replay.timeline(manager.session_factory, played)
    with manager.session_factory() as db:
        events = stored_sessions.events_of(db, played)
    frames = story["frames"]
    assert [(f["seq"], f["type"]) for f in frames] == [(e.seq, e.event_type) for e in events]
    assert all(f["time"].endswith("Z") and f["text"] for f in frames)
    assert story["session"]["status"] == "finished" and story["grid"]["rows"] == 7
    kinds = {f["type"] for f in frames}
    assert {"query_served", "answer", "answer_refused", "step", "episode_end", "greedy_check", "finished"} <= kinds


def test_frames_follow_the_agent_and_count_the_answers(manager, played):
    frames = replay.timeline(manager.session_factory, played)["frames"]
    with manager.session_factory() as db:
        total = stored_sessions.session_by_id(db, played).answers_count
    for frame in frames:
        if frame["type"] == "step":
            assert frame["agent"] == frame["detail"]["to"] and frame["death"] == frame["detail"]["drowned"]
        elif frame["type"] == "answer":
            assert frame["answers"] == frame["query_index"] + 1 and frame["query"]["seq"] == frame["query_index"]
        elif frame["type"] == "answer_refused":
            assert frame["answers"] == frame["query_index"] and frame["detail"]["agreed"] is False
        elif frame["type"] == "query_served" and frame["detail"]["kind"] == "episode_gate":
            assert frame["agent"] == [1, 5]
    assert frames[0]["answers"] == 0 and frames[-1]["type"] == "finished" and frames[-1]["answers"] == total
    answered = [f for f in frames if f["type"] == "answer"]
    assert "ms" in answered[1]["text"] and "agrees" in answered[1]["text"]


def test_the_final_replayed_policy_equals_the_live_agents(manager, played):
    replayer = replay.PolicyReplayer(manager.session_factory)
    policy = replayer.policy(played)
    live = manager._live[played]
    assert policy["answers"] == policy["answers_total"] == live.answers_received
    assert [c["position"] for c in policy["cells"]] == [list(p) for p in live.grid.free_positions()]
    assert [c["probabilities"] for c in policy["cells"]] == probabilities_of(live)
    for cell in policy["cells"]:
        assert cell["best"] == max(range(4), key=cell["probabilities"].__getitem__)
        assert sum(cell["probabilities"]) == pytest.approx(1.0)


def test_a_policy_midway_equals_a_rebuild_from_that_many_answers(manager, played):
    replayer = replay.PolicyReplayer(manager.session_factory)
    with manager.session_factory() as db:
        participant_session = stored_sessions.session_by_id(db, played)
        rows = list(stored_sessions.answers_of(db, played))
    assert replayer.policy(played, 12)["cells"] != replayer.policy(played, 0)["cells"]
    for count in (0, 12):
        expected = probabilities_of(rebuild(participant_session, rows[:count]))
        assert [c["probabilities"] for c in replayer.policy(played, count)["cells"]] == expected


def test_stepping_through_a_session_replays_it_once(manager, played):
    replayer = replay.PolicyReplayer(manager.session_factory)
    total = replayer.policy(played, 0)["answers_total"]
    forward = [replayer.policy(played, n)["cells"] for n in range(total + 1)]
    backward = [replayer.policy(played, n)["cells"] for n in range(total, -1, -1)]
    assert backward[::-1] == forward and replayer.rebuilds == 1


def test_bad_requests_are_domain_errors(manager, played):
    replayer = replay.PolicyReplayer(manager.session_factory)
    with pytest.raises(replay.AnswerCountOutOfRange, match="between 0 and"):
        replayer.policy(played, 10_000)
    with pytest.raises(SessionNotFound):
        replayer.policy(999)
    with pytest.raises(SessionNotFound):
        replay.timeline(manager.session_factory, 999)


def test_the_policy_is_drawn_as_arrows_on_the_map(manager, played):
    story = replay.timeline(manager.session_factory, played)
    cells = replay.PolicyReplayer(manager.session_factory).policy(played)["cells"]
    grid = replay.grid_of(replay.load_session(manager.session_factory, played))
    drawing = replay.policy_ascii(grid, cells).split("\n")
    assert len(drawing) == story["grid"]["rows"] and drawing[0] == "#########"
    assert sum(ch in "^v<>" for row in drawing for ch in row) == len(cells)
    assert drawing[5][5] == "G"


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory, fresh_database) -> Iterator[tuple[DataDir, int, int]]:
    """A data directory whose database holds one finished session: (dir, session id, events)."""
    from fastapi.testclient import TestClient

    from app.config import Settings
    from app.db.engine import make_engine, make_session_factory
    from app.db.migrate import upgrade_to_head
    from app.services.participant import SessionManager
    from app.web.app import create_app

    tmp_path = tmp_path_factory.mktemp("data")
    with fresh_data_dir(tmp_path) as data:
        upgrade_to_head(data.database_url)
        engine = make_engine(data.database_url)
        manager = SessionManager(make_session_factory(engine))
        token, session_id = manager.create_session(algorithm="parenting", seed=5)
        with TestClient(create_app(Settings(data_dir=tmp_path, base_url="http://testserver"), manager)) as client:
            play(f"http://testserver/s/{token}", client=client)
        with manager.session_factory() as db:
            events = len(stored_sessions.events_of(db, session_id))
        engine.dispose()
        yield data, session_id, events


@pytest.mark.subprocess
def test_cli_replay_prints_one_line_per_frame_and_the_policy(data_dir):
    data, session_id, events = data_dir
    result = data.jpal("replay", str(session_id), "--policy")
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    seq, time, *what = lines[0].split()
    assert seq == "0" and time.endswith("Z") and what == ["Q0", "asked:", "start", "episode", "1?"]
    assert "finished:" in lines[events - 1] and lines[events].startswith("policy after ")
    assert lines[events + 1] == "#########" and len(lines) == events + 1 + 7


@pytest.mark.subprocess
def test_cli_replay_of_an_unknown_session_fails_with_one_line(data_dir):
    result = data_dir[0].jpal("replay", "4242")
    assert result.returncode != 0 and result.stderr == "jpal: error: no session has id 4242\n"
