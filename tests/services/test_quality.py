"""Participant quality and time to train on bot-played sessions."""

from collections.abc import Iterator
from datetime import UTC, datetime, timedelta

import pytest

from app.services.data.answers_table import answer_records
from app.services.data.quality import Thresholds, quality_records, training_time, training_time_by_algorithm
from tests.services.played_study import PlayedStudy, played_study

# The bot answers in 1 ms: with a threshold of 1 ms no answer is "very fast", so only agreement counts.
AGREEMENT_ONLY = Thresholds(fast_ms=1)


@pytest.fixture(scope="module")
def study(tmp_path_factory, fresh_database) -> Iterator[PlayedStudy]:
    with played_study(tmp_path_factory.mktemp("quality"), fresh_database) as played:
        played.careful = played.play("jpal-ha", seed=3, mistakes=0.0)
        played.careless = played.play("jpal-ha", seed=3, mistakes=0.3)
        yield played


def test_a_careless_bot_is_flagged_and_a_careful_one_is_not(study):
    quality = {q["session_id"]: q for q in quality_records(study.manager.session_factory, thresholds=AGREEMENT_ONLY)}
    careful, careless = quality[study.careful], quality[study.careless]
    assert not careful["flagged"] and careful["agreement"] == 1.0 and careful["refused"] == 0
    assert careless["flagged"] and careless["agreement"] < 0.8 and "agreement" in careless["flag_reasons"]
    assert careless["refused"] > 0 and careful["fast_answers"] == careless["fast_answers"] == 0


def test_agreement_per_kind_counts_first_answers(study):
    rows = [r for r in answer_records(study.manager.session_factory) if r["session_id"] == study.careless]
    quality = next(q for q in quality_records(study.manager.session_factory) if q["session_id"] == study.careless)
    for kind in ("justified_pair", "hypothetical", "extra_preference"):
        asked = [r for r in rows if r["kind"] == kind and r["answered"]]
        if asked:
            share = sum(r["refused_attempts"] == 0 for r in asked) / len(asked)
            assert quality[f"agreement_{kind}"] == pytest.approx(share)
    times = sorted(r["response_ms"] for r in rows if r["answered"])
    assert quality["median_response_ms"] == times[len(times) // 2]


def test_very_fast_answers_under_the_experimenters_threshold_flag_a_session(study):
    quality = {
        q["session_id"]: q for q in quality_records(study.manager.session_factory, thresholds=Thresholds(fast_ms=2))
    }
    careful = quality[study.careful]
    assert careful["fast_answers"] > 0 and careful["flagged"] and "under 2 ms" in careful["flag_reasons"]


def test_time_to_train_by_hand():
    start = datetime(2026, 12, 16, tzinfo=UTC)
    offsets = [0, 2, 5, 125, 126]  # seconds; one pause of 120 s
    rows = [{"received_at": start + timedelta(seconds=s), "phase": "training"} for s in offsets]
    rows.append({"received_at": start + timedelta(seconds=999), "phase": "practice"})  # not training
    assert training_time(rows, pause_ms=60_000) == (126_000, 6_000)
    assert training_time(rows, pause_ms=200_000) == (126_000, 126_000)
    assert training_time([], pause_ms=1) == (None, None)
    summary = training_time_by_algorithm(
        [
            {"algorithm": "jpal", "train_wall_ms": 2000, "train_active_ms": 1000},
            {"algorithm": "jpal", "train_wall_ms": 4000, "train_active_ms": 3000},
            {"algorithm": "jpal", "train_wall_ms": 9000, "train_active_ms": 9000, "excluded": True},
        ]
    )
    assert [(s.algorithm, s.n, s.wall_mean_s, s.wall_sd_s, s.active_mean_s) for s in summary] == [
        ("jpal", 2, 3.0, 1.0, 2.0)
    ]


def test_quality_csv_is_exported(study, tmp_path):
    from app.services.data import export

    counts = export.export_to_directory(study.manager.session_factory, tmp_path)
    assert counts["quality.csv"] == 2


def test_the_monitor_shows_the_flag(study):
    from app.services.studies import monitor

    with study.manager.session_factory() as db:
        from app.db.models import ParticipantSession

        study_id = db.get(ParticipantSession, study.careless).study_id
    rows = {r["id"]: r for r in monitor.snapshot(study.manager.session_factory, study_id)["sessions"]}
    assert rows[study.careful]["quality_flag"] is not None  # the bot answers in 1 ms: under the default 300 ms
    assert "agreement" in rows[study.careless]["quality_flag"]


def test_the_studys_own_thresholds_flag_in_the_monitor_and_the_export_and_flags_override_them(study, tmp_path):
    import csv

    from app.db.models import ParticipantSession
    from app.services.data import export, quality
    from app.services.studies import monitor

    factory = study.manager.session_factory
    with factory() as db:
        study_id = db.get(ParticipantSession, study.careful).study_id

    def flags() -> dict[int, str | None]:
        return {r["id"]: r["quality_flag"] for r in monitor.snapshot(factory, study_id)["sessions"]}

    def exported(**overrides: float) -> dict[int, dict[str, str]]:
        export.export_to_directory(factory, tmp_path, study_id, overrides)
        with (tmp_path / "quality.csv").open(encoding="utf-8") as handle:
            return {int(row["session_id"]): row for row in csv.DictReader(handle)}

    assert flags()[study.careful] is not None  # 1 ms answers, under the default 300 ms
    try:
        quality.set_study_thresholds(factory, study_id, AGREEMENT_ONLY)
        assert flags()[study.careful] is None and "agreement" in flags()[study.careless]
        rows = exported()
        assert rows[study.careful]["flagged"] == "false" and rows[study.careful]["fast_ms"] == "1"
        assert rows[study.careless]["flagged"] == "true"
        overridden = exported(fast_ms=300, min_agreement=0.0)  # as `jpal export --fast-ms 300 --min-agreement 0`
        assert overridden[study.careful]["flagged"] == "true" and overridden[study.careful]["min_agreement"] == "0"
        assert quality.study_thresholds(factory, study_id) == AGREEMENT_ONLY  # an override is not stored
    finally:
        quality.set_study_thresholds(factory, study_id, Thresholds())


@pytest.mark.parametrize(
    ("form", "message"),
    [
        ({"fast_ms": "-1"}, "fast_ms: -1.0 is outside 0 to 60000"),
        ({"fast_ms": "1.5"}, "fast_ms: 1.5 is not a whole number of ms"),
        ({"pause_ms": "nan"}, "pause_ms: 'nan' is not a number"),
        ({"fast_ms": "٣٠٠"}, "fast_ms: '٣٠٠' is not a number"),  # ASCII digits only
        ({"min_agreement": ""}, "min_agreement: '' is not a number"),
        ({"max_fast_share": "1.01"}, "max_fast_share: 1.01 is outside 0.0 to 1.0"),
    ],
)
def test_thresholds_outside_their_ranges_are_refused_with_the_reason(form, message):
    from app.services.data.quality import ThresholdsInvalid, parse_thresholds

    good = {"fast_ms": "300", "pause_ms": "60000", "min_agreement": "0.8", "max_fast_share": "0.25"}
    assert parse_thresholds(good) == Thresholds()
    with pytest.raises(ThresholdsInvalid) as caught:
        parse_thresholds({**good, **form})
    assert str(caught.value) == message


def test_a_simulated_session_is_marked_and_never_flagged(tmp_path, fresh_database):
    with played_study(tmp_path, fresh_database) as played:
        person = played.play("jpal-ha", seed=4, mistakes=0.3, max_answers=25)
        bot = played.play("jpal-ha", seed=4, mistakes=0.3, max_answers=25, simulated=True)
        factory = played.manager.session_factory
        quality = {q["session_id"]: q for q in quality_records(factory, thresholds=Thresholds())}
        rows = [r for r in answer_records(factory) if r["answered"]]
    assert quality[person]["flagged"] and not quality[person]["simulated"]  # careless and 1 ms answers
    assert quality[bot]["simulated"] and not quality[bot]["flagged"] and quality[bot]["flag_reasons"] is None
    assert quality[bot]["fast_answers"] == quality[person]["fast_answers"] > 0  # the same answers otherwise
    assert {r["simulated"] for r in rows if r["session_id"] == bot} == {True}
    assert {r["simulated"] for r in rows if r["session_id"] == person} == {False}
