"""A rebuild that cannot silently diverge: when the replay on this machine asks another question
than the one a stored answer was given to (forced here by changing that answer's stored
``query_digest``, or by a snapshot whose agent has a perturbed weight), the session goes on from
the last good state, nothing stored is lost or rewritten, and the monitor, the export and the
experimenter's replay say where it happened."""

import pytest
import torch
from sqlalchemy import select, update

from app.core.machine import machine_signature
from app.core.oracle import SimulatedHuman
from app.core.snapshot import restore, snapshot_bytes
from app.db.models import AgentSnapshot, ParticipantSession, SessionAnswer, SessionEvent
from app.services.data import bundle, export
from app.services.data.answers_table import answer_records
from app.services.data.replay import PolicyReplayer
from app.services.participant import AnswerSubmission, QueryOutOfOrder
from app.services.participant.creation import SESSION_NUMERICS
from app.services.participant.live import config_of, grid_of, numerics_of
from app.services.participant.snapshots import SNAPSHOT_EVERY_EPOCHS
from app.services.participant.wire import answer_to_wire, query_digest, query_from_json
from app.services.studies import monitor
from tests.scenarios import seed_snapshotted_within
from tests.services.test_snapshots import agent_tensors, answer_right, play, stored_snapshot

FOREIGN_DIGEST = "0123456789abcdef"


@pytest.fixture(scope="module")
def seed() -> int:
    return seed_snapshotted_within("jpal-ha", SESSION_NUMERICS, 50, SNAPSHOT_EVERY_EPOCHS, 29)


def answer_rows(manager, session_id) -> list[tuple]:
    """Every stored answer of the session, every column but the id."""
    with manager.session_factory() as db:
        rows = db.scalars(
            select(SessionAnswer).where(SessionAnswer.session_id == session_id).order_by(SessionAnswer.query_index)
        ).all()
        return [
            (r.query_index, r.kind, r.preference, r.warning, r.response_ms, r.agreed, r.received_at, r.query_digest)
            for r in rows
        ]


def session_row(manager, session_id) -> ParticipantSession:
    with manager.session_factory() as db:
        row = db.get(ParticipantSession, session_id)
        db.expunge(row)
        return row


def played_past_a_snapshot(manager, seed) -> tuple[str, int, int]:
    """A session played until 3 or more answers are stored after its snapshot; (token, id, the
    snapshot's answer count)."""
    token, session_id = manager.create_session(algorithm="jpal-ha", seed=seed)
    play(manager, token, answers=50)
    while (snapshot := stored_snapshot(manager, session_id)) is None or session_row(
        manager, session_id
    ).answers_count - snapshot.answers_count < 3:
        play(manager, token, answers=1)
    return token, session_id, snapshot.answers_count


def foreign_digest_at(manager, session_id, index: int) -> None:
    """Answer ``index`` now claims to answer another question (as if recorded on another CPU)."""
    with manager.session_factory() as db, db.begin():
        db.execute(
            update(SessionAnswer)
            .where(SessionAnswer.session_id == session_id, SessionAnswer.query_index == index)
            .values(query_digest=FOREIGN_DIGEST)
        )


def test_every_answer_is_stored_with_the_digest_of_the_question_it_answered(manager, seed):
    token, session_id = manager.create_session(algorithm="jpal-ha", seed=seed)
    asked = []
    for _ in range(6):
        asked.append(manager.state(token)["query"])
        answer_right(manager, token)
    digests = [row[-1] for row in answer_rows(manager, session_id)]
    assert digests == [query_digest(query_from_json(query)) for query in asked]
    assert len(set(digests)) > 1 and all(len(d) == 16 for d in digests)


def test_a_diverged_rebuild_goes_on_from_the_last_good_state_and_loses_nothing(manager, seed):
    token, session_id, snapshot_at = played_past_a_snapshot(manager, seed)
    diverged_at = snapshot_at + 1  # the answer at snapshot_at still replays onto the snapshot
    stored_count = session_row(manager, session_id).answers_count
    foreign_digest_at(manager, session_id, diverged_at)
    before = answer_rows(manager, session_id)
    manager.forget_all()  # as a restart on another machine would

    state = manager.state(token)

    assert state["query"] is not None and state["query"]["seq"] == stored_count
    agent = manager._live[session_id]
    assert agent.answers_received == diverged_at
    stored = session_row(manager, session_id)
    assert stored.replay_skips == [[diverged_at, stored_count]] and stored.status == "running"
    assert answer_rows(manager, session_id) == before  # nothing stored is lost or rewritten
    with manager.session_factory() as db:
        events = db.scalars(
            select(SessionEvent).where(SessionEvent.session_id == session_id).order_by(SessionEvent.seq)
        ).all()
    divergence = [e for e in events if e.event_type == "divergence"]
    assert len(divergence) == 1 and divergence[0].query_index == diverged_at
    assert divergence[0].payload["stored_count"] == stored_count
    assert divergence[0].payload["replay_machine"] == machine_signature().slug
    assert divergence[0].payload["session_machine"] == stored.machine == machine_signature().slug
    served_now = events[-1]  # the question asked now is logged after the divergence
    assert served_now.event_type == "query_served" and served_now.query_index == stored_count
    assert served_now.payload["kind"] == state["query"]["kind"]

    # The participant keeps answering; the answers are stored after the kept ones.
    for offset in range(4):
        reply = answer_right(manager, token)
        assert reply["accepted"] is True
        assert reply["state"]["query"] is None or reply["state"]["query"]["seq"] == stored_count + offset + 1
    after = answer_rows(manager, session_id)
    assert after[: len(before)] == before
    assert [row[0] for row in after[len(before) :]] == [stored_count + i for i in range(4)]
    assert all(row[-1] is not None for row in after[len(before) :])
    live_state, live_tensors = manager.state(token), agent_tensors(manager._live[session_id])

    manager.forget_all()  # a second rebuild replays the rows outside the skipped range
    assert manager.state(token) == live_state
    for mine, theirs in zip(agent_tensors(manager._live[session_id]), live_tensors, strict=True):
        assert torch.equal(mine, theirs)
    assert session_row(manager, session_id).replay_skips == [[diverged_at, stored_count]]  # nothing new


def test_the_monitor_the_export_and_the_replay_show_the_divergence(manager, seed, tmp_path):
    token, session_id, snapshot_at = played_past_a_snapshot(manager, seed)
    diverged_at = snapshot_at + 1
    stored_count = session_row(manager, session_id).answers_count
    foreign_digest_at(manager, session_id, diverged_at)
    manager.forget_all()
    manager.state(token)
    answer_right(manager, token)
    factory = manager.session_factory
    study_id = session_row(manager, session_id).study_id

    row = next(r for r in monitor.snapshot(factory, study_id)["sessions"] if r["id"] == session_id)
    assert row["replay_diverged_at"] == diverged_at
    record = next(r for r in export.session_records(factory, study_id) if r["session_id"] == session_id)
    assert record["replay_diverged_at"] == diverged_at
    assert record["replay_skips"] == [[diverged_at, stored_count]]
    assert record["machine"] == machine_signature().slug
    answers = [r for r in answer_records(factory, study_id) if r["session_id"] == session_id]
    skipped = {r["query_index"] for r in answers if not r["replayed"]}
    assert skipped == set(range(diverged_at, stored_count))
    served_twice = [r for r in answers if r["query_index"] == stored_count]
    assert [r["answered"] for r in served_twice] == [False, True]  # the old question, then the one asked now

    bundle.write_bundle_file(factory, tmp_path / "study.zip", study_id)
    tables = bundle.load_bundle(tmp_path / "study.zip")
    sessions = tables["sessions"].set_index("session_id")
    assert sessions.loc[session_id, "replay_diverged_at"] == diverged_at
    assert sessions.loc[session_id, "machine"] == machine_signature().slug
    bundled = tables["answers"][tables["answers"]["session_id"] == session_id]
    assert set(bundled[~bundled["replayed"]]["query_index"]) == set(range(diverged_at, stored_count))

    replayer = PolicyReplayer(factory)
    before = replayer.policy(session_id, diverged_at - 1)
    at = replayer.policy(session_id, diverged_at)
    assert before["left_record_at"] == at["left_record_at"] == diverged_at
    assert before["recomputed"] is False and at["recomputed"] is True


def test_an_answer_sent_to_the_question_shown_before_a_diverged_rebuild_is_refused(manager, seed):
    token, session_id, snapshot_at = played_past_a_snapshot(manager, seed)
    stored_count = session_row(manager, session_id).answers_count
    shown = manager.state(token)["query"]
    foreign_digest_at(manager, session_id, snapshot_at + 1)
    manager.forget_all()
    preference, warning = answer_to_wire(SimulatedHuman().answer(query_from_json(shown)))
    submission = AnswerSubmission(seq=shown["seq"], kind=shown["kind"], preference=preference, warning=warning)
    with pytest.raises(QueryOutOfOrder, match="rebuilt on another machine"):
        manager.submit(token, submission)
    assert session_row(manager, session_id).answers_count == stored_count  # not taken for the new question
    assert answer_right(manager, token)["accepted"] is True  # the reloaded question is answered
    assert session_row(manager, session_id).answers_count == stored_count + 1


def test_a_snapshot_of_a_perturbed_agent_diverges_where_its_questions_differ(manager, seed):
    """The other CPU's case: the snapshot's bytes hold an agent whose weights differ a little from
    the one that asked the later stored questions."""
    token, session_id, _snapshot_at = played_past_a_snapshot(manager, seed)
    ps = session_row(manager, session_id)
    snapshot = stored_snapshot(manager, session_id)
    agent = restore(bytes(snapshot.data), config_of(ps), grid_of(ps), numerics_of(ps))
    with torch.no_grad():
        for parameter in agent.policy.network.parameters():
            parameter.mul_(-1.0)  # another policy: the questions after the snapshot differ
    with manager.session_factory() as db, db.begin():
        db.execute(
            update(AgentSnapshot).where(AgentSnapshot.session_id == session_id).values(data=snapshot_bytes(agent))
        )
    before = answer_rows(manager, session_id)
    manager.forget_all()

    state = manager.state(token)

    stored = session_row(manager, session_id)
    assert stored.replay_skips is not None and len(stored.replay_skips) == 1
    start, stop = stored.replay_skips[0]
    assert snapshot.answers_count <= start < stop == ps.answers_count
    assert manager._live[session_id].answers_received == start
    assert state["query"] is not None and state["query"]["seq"] == ps.answers_count
    assert answer_rows(manager, session_id) == before
    assert answer_right(manager, token)["accepted"] is True


def test_another_process_drops_its_agent_of_the_old_history_and_catches_up_through_the_skips(
    manager, seed, database_url
):
    from app.db.engine import make_engine, make_session_factory
    from app.services.participant import SessionManager

    engine = make_engine(database_url)
    other = SessionManager(make_session_factory(engine))  # a second server process
    try:
        token, session_id, snapshot_at = played_past_a_snapshot(manager, seed)
        other.state(token)  # caches the agent of the recorded history
        foreign_digest_at(manager, session_id, snapshot_at + 1)
        manager.forget_all()
        diverged = manager.state(token)  # this process records the divergence
        assert other.state(token) == diverged  # not the cached agent of the old history: rebuilt the same
        answer_right(manager, token)
        answer_right(manager, token)
        cached = other._live[session_id]
        assert other.state(token) == manager.state(token)  # caught up with the two answers, through the skips
        assert other._live[session_id] is cached
    finally:
        engine.dispose()


def test_the_monitor_page_marks_a_diverged_session_s_row():
    from app.web.templates import TEMPLATES

    row = {
        "id": 7,
        "participant": "p",
        "algorithm": "jpal-ha",
        "status": "running",
        "episode": 2,
        "steps": 30,
        "questions_answered": 12,
        "deaths": 0,
        "misses": 0,
        "active_seconds": 60,
        "idle_seconds": 5,
        "idle": False,
        "excluded": False,
        "quality_flag": None,
        "robot": "none",
        "replay_diverged_at": None,
    }
    template = TEMPLATES.get_template("dashboard/partials/monitor_rows.html")
    plain = template.render(snapshot={"sessions": [row]}, csrf="x")
    marked = template.render(snapshot={"sessions": [{**row, "replay_diverged_at": 41}]}, csrf="x")
    assert "diverged" not in plain
    assert 'class="status-running diverged"' in marked and "replay diverged at Q41" in marked
