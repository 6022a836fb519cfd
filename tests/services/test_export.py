import csv
import statistics
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta, timezone
from pathlib import Path

import pytest
from sqlalchemy import select

from app.db import exports
from app.db import sessions as stored_sessions
from app.db.models import ParticipantSession, SessionAnswer, SessionEvent
from app.services.data import export, export_columns
from app.services.simulation.bot import play
from tests.databases import DataDir, fresh_data_dir

PROJECT_ROOT = Path(__file__).resolve().parents[2]
FORMULA_LABEL = '=HYPERLINK("http://evil.example","click")'


@pytest.fixture
def played(manager, client) -> int:
    """A finished JPAL-HA session with refused answers (retry mode), labelled with a formula."""
    token, session_id = manager.create_session(algorithm="jpal-ha", seed=3, label=FORMULA_LABEL)
    play(f"http://testserver/s/{token}", client=client, mistakes=0.1, seed=1)
    return session_id


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as handle:
        return list(csv.DictReader(handle))


def parse_time(text: str) -> datetime:
    assert text.endswith("Z"), text
    return datetime.strptime(text, "%Y-%m-%dT%H:%M:%S.%fZ").replace(tzinfo=UTC)


def as_utc(value: datetime) -> datetime:
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


def test_session_rows_match_the_database(manager, played, tmp_path):
    counts = export.export_to_directory(manager.session_factory, tmp_path / "out")
    rows = read_csv(tmp_path / "out" / "sessions.csv")
    assert counts["sessions.csv"] == len(rows) == 1
    row = rows[0]
    with manager.session_factory() as db:
        stored = db.get(ParticipantSession, played)
        answers = db.scalars(select(SessionAnswer).where(SessionAnswer.session_id == played)).all()
        finished = stored_sessions.events_of(db, played, "finished")[0].payload
    assert row["session_id"] == str(played) and row["study"] == "demo" and row["status"] == "finished"
    assert row["answers_count"] == str(stored.answers_count) and row["misses"] == str(stored.misses) != "0"
    assert row["seed"] == "3" and row["p_btfq"] == "0.95" and row["excluded"] == "false"
    assert row["map"] == "/".join(stored.map_art.split("\n")) and row["url_params"] == "{}"
    for name in ("created_at", "started_at", "finished_at", "last_activity_at"):
        assert parse_time(row[name]) == as_utc(getattr(stored, name))
    for name in ("deaths", "btfqs", "steps", "human_questions", "memory_size"):
        assert row[f"final_{name}"] == str(finished[name])
    assert row["final_optimal_found"] == "true"
    for kind in export_columns.ANSWER_KINDS:
        times = [a.response_ms for a in answers if a.kind == kind]
        assert row[f"{kind}_answers"] == str(len(times)) and row[f"{kind}_total_ms"] == str(sum(times))
        if times:
            assert int(row[f"{kind}_median_ms"]) == pytest.approx(statistics.median(times), abs=0.5)
        else:
            assert row[f"{kind}_mean_ms"] == row[f"{kind}_median_ms"] == ""


def test_event_rows_match_the_log(manager, played, tmp_path):
    counts = export.export_to_directory(manager.session_factory, tmp_path)
    rows = read_csv(tmp_path / "events.csv")
    with manager.session_factory() as db:
        events = stored_sessions.events_of(db, played)
    assert counts["events.csv"] == len(rows) == len(events)
    for row, event in zip(rows, events, strict=True):
        assert (row["session_id"], row["seq"], row["event_type"]) == (str(played), str(event.seq), event.event_type)
        assert parse_time(row["created_at"]) == as_utc(event.created_at)
        payload = event.payload
        if event.event_type == "step":
            assert [row["from_row"], row["from_col"], row["to_row"], row["to_col"]] == [
                str(v) for v in (*payload["from"], *payload["to"])
            ]
            assert row["action"] == str(payload["action"]) and row["drowned"] in ("true", "false")
        elif event.event_type == "query_served" and payload["kind"] != "episode_gate":
            assert row["board"] == "/".join(payload["board"]) and row["position_row"] == str(payload["position"][0])
            assert parse_time(row["served_at"]) == datetime.fromisoformat(payload["served_at"])
        elif event.event_type in ("answer", "answer_refused"):
            assert row["response_ms"] == str(payload["response_ms"]) and row["kind"] == payload["kind"]
            assert row["agreed"] == ("true" if payload["agreed"] else "false")
    assert rows[-1]["event_type"] == "finished" and '"human_questions"' in rows[-1]["extra"]
    assert rows[-1]["steps"] == ""  # the final counters stay in extra, not in the episode columns


def test_headers_and_codebook_follow_the_column_lists(manager, played, tmp_path):
    export.export_to_directory(manager.session_factory, tmp_path)
    for name, columns in export_columns.FILES.items():
        with (tmp_path / name).open(encoding="utf-8") as handle:
            assert next(csv.reader(handle)) == [c.name for c in columns]
    codebook = read_csv(tmp_path / "codebook.csv")
    assert [(r["file"], r["column"]) for r in codebook] == [
        (file, c.name) for file, columns in export_columns.FILES.items() for c in columns
    ]
    assert all(r["type"] in {"integer", "number", "boolean", "string", "datetime", "json"} for r in codebook)
    assert all(r["description"] for r in codebook)


def test_formulas_are_neutralised_but_numbers_stay_numbers(manager, played, tmp_path):
    for text in ("=1+1", "+1", "-x", "@y", "\tz", "\rz", "-", "+", "-1+2"):
        assert export.cell(text) == "'" + text
    for value, expected in ((-51, "-51"), (-51.0, "-51"), (-0.5, "-0.5"), ("-51", "-51"), ("-1e-05", "-1e-05")):
        assert export.cell(value) == expected
    assert export.cell("plain") == "plain" and export.cell(None) == "" and export.cell(True) == "true"
    export.export_to_directory(manager.session_factory, tmp_path)
    assert read_csv(tmp_path / "sessions.csv")[0]["label"] == "'" + FORMULA_LABEL
    returns = [r["hidden_return"] for r in read_csv(tmp_path / "events.csv") if r["hidden_return"]]
    assert any(r.startswith("-") for r in returns) and all(float(r) == float(r.lstrip("'")) for r in returns)


def test_times_are_utc_with_a_z():
    naive = datetime(2026, 12, 14, 22, 5, 3, 123456)
    assert export.iso_utc(naive) == "2026-12-14T22:05:03.123456Z"
    paris = datetime(2026, 12, 14, 23, 5, 3, 123456, tzinfo=timezone(timedelta(hours=1)))
    assert export.iso_utc(paris) == "2026-12-14T22:05:03.123456Z"


def test_a_study_without_sessions_gives_headers_only(manager, tmp_path):
    with manager.session_factory() as db, db.begin():
        study_id = stored_sessions.get_or_create_study(db, "empty").id
    manager.create_session(study_name="busy")
    counts = export.export_to_directory(manager.session_factory, tmp_path / "new" / "dir", study_id)
    assert counts["sessions.csv"] == counts["events.csv"] == 0 and counts["codebook.csv"] > 0
    for name in ("sessions.csv", "events.csv"):
        assert (tmp_path / "new" / "dir" / name).read_text(encoding="utf-8").count("\n") == 1


def test_a_study_export_holds_only_that_study(manager, played, tmp_path):
    other_id = manager.create_session(study_name="other", seed=1)[1]
    with manager.session_factory() as db:
        other_study = db.get(ParticipantSession, other_id).study_id
    export.export_to_directory(manager.session_factory, tmp_path, other_study)
    assert [r["session_id"] for r in read_csv(tmp_path / "sessions.csv")] == [str(other_id)]
    assert {r["session_id"] for r in read_csv(tmp_path / "events.csv")} == {str(other_id)}
    everything = export.export_to_directory(manager.session_factory, tmp_path / "all")
    assert everything["sessions.csv"] == 2


def test_an_unknown_study_is_an_error(manager, tmp_path):
    with pytest.raises(export.UnknownStudy, match="no study has id 99"):
        export.export_to_directory(manager.session_factory, tmp_path, 99)
    assert not (tmp_path / "sessions.csv").exists()


def test_records_are_read_lazily_in_batches(manager, played, monkeypatch):
    for seed in (1, 2):
        manager.create_session(seed=seed)
    calls = []
    real_batch = exports.event_batch
    monkeypatch.setattr(exports, "event_batch", lambda *args: calls.append(args[-1]) or real_batch(*args))
    records = export.event_records(manager.session_factory, batch_size=7)
    first = next(records)
    assert first["seq"] == 0 and len(calls) == 1  # one batch read, not the table
    rest = list(records)
    with manager.session_factory() as db:
        total = len(db.scalars(select(SessionEvent.id)).all())
    assert 1 + len(rest) == total and len(calls) == total // 7 + 1
    keys = [(r["session_id"], r["seq"]) for r in [first, *rest]]
    assert keys == sorted(keys) and len(set(keys)) == total
    ids = [r["session_id"] for r in export.session_records(manager.session_factory, batch_size=1)]
    assert ids == sorted(ids) and len(ids) == 3


def test_csv_chunks_stream_the_rows(manager, played):
    columns = export_columns.EVENT_COLUMNS
    chunks = list(export.csv_chunks(columns, export.event_records(manager.session_factory), rows_per_chunk=10))
    with manager.session_factory() as db:
        total = len(stored_sessions.events_of(db, played))
    assert len(chunks) == total // 10 + 1 and chunks[0].startswith("session_id,seq,")
    assert "".join(chunks).count("\r\n") == total + 1


def test_docs_codebook_is_up_to_date():
    path = PROJECT_ROOT / "docs" / "codebook.md"
    assert path.read_text(encoding="utf-8") == export.codebook_markdown(), (
        "docs/codebook.md is stale: run `.venv/bin/python -m app.services.data.export docs/codebook.md`"
    )


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory, fresh_database) -> Iterator[DataDir]:
    """A data directory whose database holds one finished session (played through the API)."""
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
        token, _ = manager.create_session(algorithm="jpal", seed=5, study_name="cli")
        with TestClient(create_app(Settings(data_dir=tmp_path, base_url="http://testserver"), manager)) as client:
            play(f"http://testserver/s/{token}", client=client)
        engine.dispose()
        yield data


@pytest.mark.subprocess
def test_cli_export_writes_the_three_files_and_prints_row_counts(data_dir):
    out = data_dir.path / "export"
    result = data_dir.jpal("export", "--out", str(out))
    assert result.returncode == 0, result.stderr
    events = read_csv(out / "events.csv")
    assert "sessions.csv: 1 rows" in result.stdout and f"events.csv: {len(events)} rows" in result.stdout
    assert read_csv(out / "sessions.csv")[0]["status"] == "finished" and (out / "codebook.csv").exists()


@pytest.mark.subprocess
def test_cli_export_of_an_unknown_study_fails_with_one_line(data_dir):
    result = data_dir.jpal("export", "--study", "42", "--out", str(data_dir.path / "x"))
    assert result.returncode != 0 and result.stderr == "jpal: error: no study has id 42\n"


@pytest.mark.subprocess
def test_cli_export_writes_a_bundle_and_preferences(data_dir):
    import json
    import zipfile

    bundle, jsonl = data_dir.path / "b" / "study.zip", data_dir.path / "p.jsonl"
    result = data_dir.jpal("export", "--bundle", str(bundle), "--preferences", str(jsonl))
    assert result.returncode == 0, result.stderr
    assert f"{bundle / 'answers.csv'}:" in result.stdout and f"{jsonl}:" in result.stdout
    assert "datapackage.json" in zipfile.ZipFile(bundle).namelist()
    lines = jsonl.read_text(encoding="utf-8").splitlines()
    assert f"{jsonl}: {len(lines)} rows" in result.stdout and json.loads(lines[0])["session_id"] == 1


@pytest.mark.subprocess
def test_cli_export_needs_a_target(data_dir):
    result = data_dir.jpal("export")
    assert result.returncode != 0 and result.stderr.startswith("jpal: error:") and "--bundle" in result.stderr
    assert result.stderr.count("\n") == 1
