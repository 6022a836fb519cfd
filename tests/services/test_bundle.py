"""The study bundle: frictionless validates it, pandas reads it back with the declared dtypes."""

import csv
import io
import json
import zipfile
from collections.abc import Iterator

import pytest

from app.services.data import bundle, export, export_columns
from tests.services.played_study import PlayedStudy, played_study


@pytest.fixture(scope="module")
def study(tmp_path_factory, fresh_database) -> Iterator[PlayedStudy]:
    with played_study(tmp_path_factory.mktemp("bundle"), fresh_database) as played:
        played.play("jpal-ha", seed=3, mistakes=0.2)
        played.play("jpal", seed=5, mistakes=0.0, max_answers=15)
        with played.manager.session_factory() as db, db.begin():
            from app.db.models import ParticipantSession

            db.get(ParticipantSession, 1).label = '=HYPERLINK("x")'  # a neutralised cell must come back
            db.get(ParticipantSession, 2).url_params = {"PROLIFIC_PID": "abc"}
        yield played


@pytest.fixture(scope="module")
def bundle_path(study):
    path = study.path / "out" / "study.zip"
    counts = bundle.write_bundle_file(study.manager.session_factory, path, 1)
    assert counts["sessions.csv"] == 2
    return path


def test_the_bundle_holds_every_table_the_codebook_and_the_configuration(bundle_path):
    with zipfile.ZipFile(bundle_path) as archive:
        names = archive.namelist()
        package = json.loads(archive.read("datapackage.json"))
        config = json.loads(archive.read("study.json"))
    assert sorted(names) == sorted([*bundle.bundle_files(), "study.json", "datapackage.json"])
    assert [r["path"] for r in package["resources"]] == list(bundle.bundle_files())
    assert config["studies"][0]["name"] == "demo" and config["studies"][0]["algorithms"]


def test_frictionless_validates_the_bundle(bundle_path, tmp_path):
    from frictionless import validate

    with zipfile.ZipFile(bundle_path) as archive:
        archive.extractall(tmp_path)
    report = validate(str(tmp_path / "datapackage.json"))
    assert report.valid, report.flatten(["rowNumber", "fieldName", "type", "note"])[:10]


def test_the_package_declares_primary_and_foreign_keys_and_frictionless_checks_them(bundle_path, tmp_path):
    from frictionless import validate

    with zipfile.ZipFile(bundle_path) as archive:
        package = json.loads(archive.read("datapackage.json"))
        archive.extractall(tmp_path)
    schemas = {resource["path"]: resource["schema"] for resource in package["resources"]}
    assert set(schemas) == set(bundle.PRIMARY_KEYS)
    assert schemas["sessions.csv"]["primaryKey"] == "session_id" and "foreignKeys" not in schemas["sessions.csv"]
    assert schemas["answers.csv"]["primaryKey"] == ["session_id", "query_index"]
    for file in ("events.csv", "answers.csv", "quality.csv", "robot_moves.csv", "questionnaire.csv"):
        [key] = schemas[file]["foreignKeys"]
        assert key == {"fields": "session_id", "reference": {"resource": "sessions", "fields": "session_id"}}
    path = tmp_path / "answers.csv"
    rows = list(csv.reader(path.open(encoding="utf-8", newline="")))
    rows.append(rows[1])  # the same (session, question) twice
    with path.open("w", encoding="utf-8", newline="") as handle:
        csv.writer(handle).writerows(rows)
    report = validate(str(tmp_path / "datapackage.json"))
    assert not report.valid and "primary-key" in {e[0] for e in report.flatten(["type"])}


def test_frictionless_catches_a_value_outside_the_schema(bundle_path, tmp_path):
    from frictionless import validate

    with zipfile.ZipFile(bundle_path) as archive:
        archive.extractall(tmp_path)
    path = tmp_path / "answers.csv"
    rows = list(csv.reader(path.open(encoding="utf-8", newline="")))
    rows[1][rows[0].index("kind")] = "guess"  # not an allowed value
    with path.open("w", encoding="utf-8", newline="") as handle:
        csv.writer(handle).writerows(rows)
    report = validate(str(tmp_path / "datapackage.json"))
    assert not report.valid
    assert {e[1] for e in report.flatten(["type", "fieldName"])} == {"kind"}


def test_schema_and_codebook_come_from_the_same_columns(bundle_path):
    with zipfile.ZipFile(bundle_path) as archive:
        package = json.loads(archive.read("datapackage.json"))
        codebook = list(csv.DictReader(io.TextIOWrapper(archive.open("codebook.csv"), encoding="utf-8")))
    described = {(r["file"], r["column"]): r["description"] for r in codebook}
    for resource in package["resources"][:-1]:
        assert [f["name"] for f in resource["schema"]["fields"]] == [
            c.name for c in export_columns.FILES[resource["path"]]
        ]
        for field in resource["schema"]["fields"]:
            assert field["description"] == described[(resource["path"], field["name"])]
    answers = next(r for r in package["resources"] if r["name"] == "answers")["schema"]["fields"]
    response = next(f for f in answers if f["name"] == "response_ms")
    assert response["unit"] == "ms" and response["type"] == "integer"


def test_pandas_round_trip_with_declared_dtypes(bundle_path, study):
    frames = bundle.load_bundle(bundle_path)
    assert set(frames) == {name.removesuffix(".csv") for name in bundle.bundle_files()}
    expected = {"integer": "Int64", "number": "Float64", "boolean": "boolean", "string": "string"}
    for file, columns in bundle.bundle_files().items():
        frame = frames[file.removesuffix(".csv")]
        for column in columns:
            dtype = str(frame[column.name].dtype)
            if column.type == "datetime":
                assert dtype.startswith("datetime64") and "UTC" in dtype, column.name
            elif column.type == "json":
                assert dtype == "object"
            else:
                assert dtype == expected[column.type], column.name
    sessions = frames["sessions"]
    assert sessions["label"].iloc[0] == '=HYPERLINK("x")' and sessions["label"].isna().iloc[1]
    assert sessions["url_params"].iloc[1] == {"PROLIFIC_PID": "abc"}
    answers = frames["answers"]
    with zipfile.ZipFile(bundle_path) as archive:
        original = list(csv.DictReader(io.TextIOWrapper(archive.open("answers.csv"), encoding="utf-8")))
    assert len(answers) == len(original)
    assert answers["response_ms"].sum() == sum(int(r["response_ms"]) for r in original if r["response_ms"])
    assert answers["response_ms"].isna().sum() == sum(r["response_ms"] == "" for r in original) == 1
    assert answers["participant"].iloc[-1] == "abc" and answers["served_at"].is_monotonic_increasing


def test_bundle_of_an_unknown_study_fails_and_leaves_nothing(study, tmp_path):
    with pytest.raises(export.UnknownStudy):
        bundle.write_bundle_file(study.manager.session_factory, tmp_path / "x.zip", 99)
    assert list(tmp_path.iterdir()) == []


def test_parquet_tables_have_the_bundles_schema_and_round_trip_through_pandas(study, bundle_path, tmp_path):
    import pandas as pd
    import pyarrow.parquet as pq

    from app.services.data import files as data_exports
    from app.services.data import parquet_tables

    out = tmp_path / "parquet"
    written = dict(data_exports.run_export(study.manager.session_factory, 1, out, None, None, parquet=True))
    assert sorted(p.name for p in written) == sorted(f.removesuffix(".csv") + ".parquet" for f in bundle.bundle_files())
    expected = {"integer": "Int64", "number": "Float64", "boolean": "boolean", "string": "string", "json": "string"}
    for file, columns in bundle.bundle_files().items():
        path = out / (file.removesuffix(".csv") + ".parquet")
        frame = pd.read_parquet(path, dtype_backend="numpy_nullable")  # plain pandas, no help from us
        assert list(frame.columns) == [c.name for c in columns]
        for column in columns:
            dtype = str(frame[column.name].dtype)
            wanted = "datetime64[us, UTC]" if column.type == "datetime" else expected[column.type]
            assert dtype == wanted, (file, column.name, dtype)
        schema = pq.read_schema(path)
        assert json.loads(schema.metadata[b"frictionless:schema"]) == bundle.table_schema(columns)
        assert schema.field(columns[0].name).metadata[b"description"].decode() == columns[0].described()
    from_parquet = parquet_tables.load_parquet(out)
    from_csv = bundle.load_bundle(bundle_path)
    assert from_parquet.keys() == from_csv.keys()
    for name, frame in from_csv.items():
        pd.testing.assert_frame_equal(from_parquet[name], frame, obj=name)
    assert from_parquet["sessions"]["label"].iloc[0] == '=HYPERLINK("x")'  # stored as is: no spreadsheet here


def test_study_json_round_trips_every_option_of_the_study_form(manager, tmp_path):
    """Every option set away from its default comes back from study.json; the entry key (it opens
    the study) is left out and the completion codes are withheld (they are typed into a platform)."""
    from app.db.models import Study
    from app.services.participant.protocol.spec import EXAMPLE_PROTOCOL
    from app.services.studies import catalogue as studies
    from app.services.studies.form import StudyForm, validate_study

    form = StudyForm(
        name="every option",
        description="all set",
        algorithms=["jpal", "parenting"],
        setting="relaxed",
        p_btfq="0.5",
        p_rec="0.25",
        p_atfq="0.75",
        answer_check="accept",
        completion_redirect_url="https://example.org/done?cc={code}",
        links="0",
        robot_wait="on",
        robot_timeout_s="45",
        robot_shows_position="on",
        atfq_state="current",
        language="de",
        max_participants="12",
        count_inactive="",
        completion_code_mode="fixed",
        fixed_completion_code="C0DE1234",
        screenout_redirect_url="https://example.org/out",
        screenout_code="OUT12345",
        seed_policy="list",
        seeds="3, 5, 8",
        idle_limit_min="12",
        resume_policy="browser",
        entry_rate_limit="7",
        require_recruitment_id="on",
        start_deadline_min="9",
        protocol=json.dumps(EXAMPLE_PROTOCOL),
    )
    design, links = validate_study(form)
    study_id, _ = studies.create_study(manager.session_factory, design, links, "http://testserver")
    path = tmp_path / "study.zip"
    bundle.write_bundle_file(manager.session_factory, path, study_id)
    with zipfile.ZipFile(path) as archive:
        [config] = json.loads(archive.read("study.json"))["studies"]
    with manager.session_factory() as db:
        stored = db.get(Study, study_id)
        columns = {column.key for column in Study.__table__.columns}
        assert set(config) == (columns - {"entry_key", "owner_id", "map_art"}) | {"map", "changes"}
        for name in columns - {
            "entry_key",
            "owner_id",
            "map_art",
            "created_at",
            "fixed_completion_code",
            "screenout_code",
        }:
            assert config[name] == getattr(stored, name), name
    assert stored.entry_key not in json.dumps(config)
    assert config["fixed_completion_code"] == config["screenout_code"] == "(withheld)"
    assert config["atfq_state"] == "current" and config["language"] == "de" and config["robot_shows_position"]
    assert config["seed_policy"] == "list" and config["seed_list"] == [3, 5, 8] and config["idle_limit_min"] == 12
    assert config["protocol"] == stored.protocol and config["robot_timeout_s"] == 45
    assert config["resume_policy"] == "browser" and config["entry_rate_limit"] == 7
    assert config["start_deadline_min"] == 9
    assert config["require_recruitment_id"] is True and config["changes"] == []  # no change since its creation
