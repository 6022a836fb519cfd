"""`jpal study create|update|show`: a study as a file (docs/running-a-study.md, "A study as a
file"), on a real database through real subprocesses."""

from __future__ import annotations

import json

import pytest

from tests.databases import fresh_data_dir

FULL = {
    "name": "rq-full",
    "description": "every option of the New-study form",
    "algorithms": ["jpal-ha", "jpal"],
    "setting": "relaxed",
    "p_btfq": 0.5,
    "p_rec": None,
    "p_atfq": 0.25,
    "map_art": "#####\n#A.G#\n#####",
    "answer_check": "accept",
    "completion_redirect_url": "https://app.prolific.com/submissions/complete?cc={code}",
    "robot_wait": True,
    "robot_timeout_s": 45,
    "robot_shows_position": True,
    "atfq_state": "recorded",
    "language": "de",
    "max_participants": 40,
    "count_inactive": False,
    "completion_code_mode": "fixed",
    "fixed_completion_code": "C1A2B3",
    "screenout_redirect_url": "https://app.prolific.com/submissions/complete?cc={code}",
    "screenout_code": "SCREEN1",
    "seed_policy": "list",
    "seeds": [3, 1, 4],
    "idle_limit_min": 12,
    "protocol": {
        "pages": {"consent": False, "instructions": True, "practice": False, "questionnaire": True, "debrief": True},
        "questionnaire": [{"type": "nasa_tlx"}],
    },
}


@pytest.fixture
def data_dir(tmp_path):
    with fresh_data_dir(tmp_path) as directory:
        yield directory


def one_line_error(result, *words):
    assert result.returncode != 0, result.stdout
    assert result.stderr.startswith("jpal: error:") and len(result.stderr.splitlines()) == 1, result.stderr
    for word in words:
        assert word in result.stderr, result.stderr


def test_show_then_create_round_trips_every_option_of_the_form(data_dir, tmp_path):
    source = tmp_path / "study.json"
    source.write_text(json.dumps(FULL), encoding="utf-8")
    made = data_dir.jpal("study", "create", str(source))
    assert made.returncode == 0, made.stderr
    assert "/join/" in made.stdout
    shown = data_dir.jpal("study", "show", "rq-full")
    assert shown.returncode == 0, shown.stderr
    definition = json.loads(shown.stdout)
    assert "entry_key" not in shown.stdout and "/join/" not in shown.stdout  # the entry link is not in the file
    for key, value in FULL.items():
        if key == "protocol":
            assert definition["protocol"]["pages"] == value["pages"]
        else:
            assert definition[key] == value, key
    again = data_dir.jpal("study", "create", "--name", "rq-copy", "-", stdin=shown.stdout)
    assert again.returncode == 0, again.stderr
    copy = json.loads(data_dir.jpal("study", "show", "rq-copy").stdout)
    assert copy.pop("name") == "rq-copy" and definition.pop("name") == "rq-full"
    assert copy == definition


def test_a_toml_file_is_read_too(data_dir, tmp_path):
    source = tmp_path / "study.toml"
    source.write_text(
        'name = "rq-toml"\nalgorithms = ["jpal"]\nmax_participants = 5\nseed_policy = "fixed"\nseeds = [7]\n'
    )
    assert data_dir.jpal("study", "create", str(source)).returncode == 0
    definition = json.loads(data_dir.jpal("study", "show", "rq-toml").stdout)
    assert definition["algorithms"] == ["jpal"] and definition["max_participants"] == 5 and definition["seeds"] == [7]
    assert definition["idle_limit_min"] == 30 and definition["count_inactive"] is True  # the form's defaults


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("{not json", ["study file", "JSON"]),
        ('{"name": "x", "quota": 3}', ["unknown key 'quota'"]),
        ('{"name": "x", "max_participants": 0}', ["max_participants"]),
        ('{"name": "x", "algorithms": "jpal"}', ["algorithms", "list"]),
        ('{"name": "x", "completion_code_mode": "fixed"}', ["fixed_completion_code"]),
        ('{"name": "x", "protocol": {"pages": {"nope": true}}}', ["protocol"]),
        ("[1, 2]", ["study file", "object"]),
    ],
)
def test_bad_input_is_one_line(data_dir, text, words):
    one_line_error(data_dir.jpal("study", "create", "-", stdin=text), *words)


def test_update_changes_the_terms_and_refuses_what_sessions_already_run(data_dir, tmp_path):
    assert data_dir.jpal("study", "create", "-", stdin='{"name": "rq-up", "algorithms": ["jpal"]}').returncode == 0
    terms = data_dir.jpal("study", "update", "rq-up", "-", stdin='{"max_participants": 9, "idle_limit_min": 5}')
    assert terms.returncode == 0, terms.stderr
    shown = json.loads(data_dir.jpal("study", "show", "rq-up").stdout)
    assert shown["max_participants"] == 9 and shown["idle_limit_min"] == 5 and shown["algorithms"] == ["jpal"]
    assert data_dir.jpal("study", "update", "rq-up", "-", stdin='{"setting": "relaxed"}').returncode == 0
    assert data_dir.jpal("link", "--study", "rq-up", "--algorithm", "jpal", "--setting", "relaxed").returncode == 0
    one_line_error(
        data_dir.jpal("study", "update", "rq-up", "-", stdin='{"setting": "conservative"}'), "setting", "sessions"
    )
    quota = data_dir.jpal("study", "update", "rq-up", "-", stdin='{"max_participants": 20}')
    assert quota.returncode == 0, quota.stderr
    one_line_error(data_dir.jpal("study", "update", "rq-up", "-", stdin='{"name": "other"}'), "name")
    one_line_error(data_dir.jpal("study", "show", "nobody"), "nobody")
    one_line_error(data_dir.jpal("study", "create", "-", stdin='{"name": "rq-up"}'), "already exists")
