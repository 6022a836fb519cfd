"""The human model file: written and read back unchanged, validated on load with one clear line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from app.services.planning import MODEL_VERSION, ModelError, load_model, mistakes_model, save_model


def _write(tmp_path: Path, document: object) -> Path:
    path = tmp_path / "model.json"
    path.write_text(json.dumps(document), encoding="utf-8")
    return path


def test_a_saved_model_loads_back_the_same(tmp_path):
    model = mistakes_model(0.1)
    save_model(model, tmp_path / "m.json")
    loaded = load_model(tmp_path / "m.json")
    assert loaded.as_json() == model.as_json()
    assert loaded.departure_rates() == model.departure_rates()
    assert loaded.departure_rates().rate("justified_pair", "missed_warning") == 0.1
    assert loaded.departure_rates().rate("pair", "other_move") == 0.05


def test_a_hand_written_model_may_give_bare_rates_and_times(tmp_path):
    path = _write(
        tmp_path,
        {
            "format": "jpal-human-model",
            "version": MODEL_VERSION,
            "kinds": {
                "hypothetical": {"departures": {"missed_warning": 0.25}},
                "episode_gate": {"response_ms": {"mu": 7.0, "sigma": 0.0}},
            },
        },
    )
    model = load_model(path)
    assert model.departure_rates().rate("hypothetical", "missed_warning") == 0.25
    assert model.mean_ms("episode_gate") == pytest.approx(1096.633, abs=1e-3)
    assert model.mean_ms("pair") is None


@pytest.mark.parametrize(
    ("document", "message"),
    [
        ({"format": "jpal-human-model", "version": 2, "kinds": {}}, "version 2 is not supported"),
        ({"version": 1, "kinds": {}}, "not a human model"),
        ({"format": "jpal-human-model", "version": 1, "kinds": {"gate": {}}}, "unknown query kind 'gate'"),
        (
            {"format": "jpal-human-model", "version": 1, "kinds": {"pair": {"departures": {"missed_warning": 0.1}}}},
            "pair: unknown departure 'missed_warning'",
        ),
        (
            {"format": "jpal-human-model", "version": 1, "kinds": {"pair": {"departures": {"other_move": 1.2}}}},
            "pair.other_move must be a number within [0, 1]",
        ),
        (
            {
                "format": "jpal-human-model",
                "version": 1,
                "kinds": {"pair": {"departures": {"other_move": 0.6, "no_preference": 0.6}}},
            },
            "other_move + no_preference must not exceed 1",
        ),
        (
            {"format": "jpal-human-model", "version": 1, "kinds": {"pair": {"response_ms": {"mu": "x", "sigma": 1}}}},
            "pair.response_ms needs finite numbers",
        ),
    ],
)
def test_a_bad_model_is_refused_in_one_line_naming_the_file(tmp_path, document, message):
    path = _write(tmp_path, document)
    with pytest.raises(ModelError) as caught:
        load_model(path)
    text = str(caught.value)
    assert message in text
    assert text.startswith(str(path))
    assert "\n" not in text


def test_a_file_that_is_not_json_is_refused(tmp_path):
    path = tmp_path / "model.json"
    path.write_text("{not json", encoding="utf-8")
    with pytest.raises(ModelError, match="not a JSON document"):
        load_model(path)
