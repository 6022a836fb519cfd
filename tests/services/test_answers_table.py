"""answers.csv on bot-played sessions: one row per served question, counts as in sessions.csv."""

import csv
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.db import sessions as stored_sessions
from app.services.data import export, export_columns
from app.services.data.answers_table import ANSWER_COLUMNS, answer_records
from tests.services.played_study import PlayedStudy, played_study


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


@pytest.fixture(scope="module")
def study(tmp_path_factory, fresh_database) -> Iterator[PlayedStudy]:
    """A finished JPAL-HA session with refused answers, a finished Parenting one in accept mode
    with wrong answers kept, and a JPAL session stopped after 12 answers."""
    with played_study(tmp_path_factory.mktemp("answers"), fresh_database) as played:
        played.play("jpal-ha", seed=3, mistakes=0.2)
        played.play("parenting", seed=4, mistakes=0.2, answer_check="accept")
        played.play("jpal", seed=5, mistakes=0.2, max_answers=12)
        export.export_to_directory(played.manager.session_factory, played.path / "out")
        yield played


@pytest.fixture
def manager(study):
    return study.manager


@pytest.fixture
def exported(study) -> Path:
    return study.path / "out"


def test_one_row_per_served_question(manager, exported):
    rows = read_csv(exported / "answers.csv")
    with manager.session_factory() as db:
        served = [e for sid in (1, 2, 3) for e in stored_sessions.events_of(db, sid, "query_served")]
    assert [(r["session_id"], r["query_index"]) for r in rows] == [
        (str(e.session_id), str(e.query_index)) for e in served
    ]
    assert [r["kind"] for r in rows] == [e.payload["kind"] for e in served]


def test_counts_match_sessions_csv(exported):
    rows = read_csv(exported / "answers.csv")
    sessions = {s["session_id"]: s for s in read_csv(exported / "sessions.csv")}
    assert len(sessions) == 3
    for session_id, session in sessions.items():
        mine = [r for r in rows if r["session_id"] == session_id]
        answered = [r for r in mine if r["answered"] == "true"]
        assert len(answered) == int(session["answers_count"])
        assert sum(int(r["refused_attempts"]) for r in mine) == int(session["misses"])
        kinds = Counter(r["kind"] for r in answered)
        for kind in export_columns.ANSWER_KINDS:
            assert kinds[kind] == int(session[f"{kind}_answers"])
            assert sum(int(r["response_ms"]) for r in answered if r["kind"] == kind) == int(session[f"{kind}_total_ms"])
        assert all(r["algorithm"] == session["algorithm"] for r in mine)
    unfinished = [r for r in rows if r["session_id"] == "3"]
    assert unfinished[-1]["answered"] == "false" and unfinished[-1]["response_ms"] == ""
    assert sum(r["answered"] == "true" for r in unfinished) == 12


def test_refusals_and_agreement_follow_the_simulated_human(exported):
    rows = [r for r in read_csv(exported / "answers.csv") if r["is_question"] == "true" and r["answered"] == "true"]
    retry = [r for r in rows if r["answer_check"] == "retry"]
    accept = [r for r in rows if r["answer_check"] == "accept"]
    assert any(int(r["refused_attempts"]) for r in retry) and all(r["refused_attempts"] == "0" for r in accept)
    assert any(r["agreed"] == "false" for r in accept) and all(r["agreed"] == "true" for r in retry)
    for row in rows:
        same = (row["preference"], row["warning"]) == (row["human_preference"], row["human_warning"])
        assert same == (row["agreed"] == "true"), row
        assert int(row["attempts"]) == int(row["refused_attempts"]) + 1
        assert (row["first_attempt_agreed"] == "true") == (row["refused_attempts"] == "0" and row["agreed"] == "true")


def test_episode_and_step_place_each_question(manager, exported):
    rows = [r for r in read_csv(exported / "answers.csv") if r["session_id"] == "1"]
    with manager.session_factory() as db:
        steps = stored_sessions.events_of(db, 1, "step")
    gates = [r for r in rows if r["kind"] == "episode_gate"]
    assert [int(r["episode"]) for r in gates] == list(range(1, len(gates) + 1))
    for row in rows:
        if row["is_question"] == "true":
            earlier = [s for s in steps if s.query_index < int(row["query_index"])]
            in_episode = [s for s in earlier if s.payload["episode"] == int(row["episode"])]
            assert int(row["step"]) == len(in_episode)
            if in_episode:  # the question is about where the last move led, unless after the fact
                assert (
                    row["after_the_fact"] == "true"
                    or [int(row["position_row"]), int(row["position_col"])] == (in_episode[-1].payload["to"])
                )


def test_answers_csv_header_and_codebook(exported):
    with (exported / "answers.csv").open(encoding="utf-8") as handle:
        assert next(csv.reader(handle)) == [c.name for c in ANSWER_COLUMNS]
    codebook = [r for r in read_csv(exported / "codebook.csv") if r["file"] == "answers.csv"]
    assert [r["column"] for r in codebook] == [c.name for c in ANSWER_COLUMNS]
    assert "Unit: ms." in next(r["description"] for r in codebook if r["column"] == "response_ms")


def test_records_stream_a_batch_of_sessions_at_a_time(manager, exported, monkeypatch):
    from app.db import answers_table as db_answers
    from app.services.data import answers_table

    monkeypatch.setattr(answers_table, "SESSIONS_PER_BATCH", 1)
    calls = []
    real = db_answers.question_events
    monkeypatch.setattr(db_answers, "question_events", lambda db, ids: calls.append(list(ids)) or real(db, ids))
    records = answer_records(manager.session_factory)
    first = next(records)
    assert first["session_id"] == 1 and calls == [[1]]
    rest = list(records)
    assert calls == [[1], [2], [3]] and len(rest) + 1 == len(read_csv(exported / "answers.csv"))
