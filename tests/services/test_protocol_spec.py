"""The protocol configuration, its Markdown texts, the practice script and the questionnaire's
checks, without a database."""

import json

import pytest

from app.core.gridworld import DEFAULT_MAP, GridMap
from app.core.oracle import SimulatedHuman
from app.services.participant.protocol.markdown import render_markdown
from app.services.participant.protocol.practice import NoPracticeQuestions, check_practice, practice_questions
from app.services.participant.protocol.questionnaire import QuestionnaireInvalid, checked_answers
from app.services.participant.protocol.spec import (
    DEFAULT_PROTOCOL,
    EXAMPLE_PROTOCOL,
    TLX_IDS,
    ProtocolSpecError,
    parse_protocol,
    parse_protocol_text,
    protocol_of,
)
from app.services.participant.wire import answer_to_wire, query_json, query_kind


def test_the_empty_protocol_is_the_flow_studies_had():
    assert parse_protocol_text("  ") is None
    assert protocol_of(None) is DEFAULT_PROTOCOL
    on = {
        page
        for page in ("consent", "instructions", "practice", "questionnaire", "debrief")
        if DEFAULT_PROTOCOL.on(page)
    }
    assert on == {"instructions"}


def test_pages_with_content_are_on_by_default_and_can_be_turned_off():
    spec = parse_protocol({"consent_text": "Agree?", "questionnaire": [{"type": "nasa_tlx"}]})
    assert spec.on("consent") and spec.on("questionnaire") and not spec.on("practice") and not spec.on("debrief")
    off = parse_protocol({"consent_text": "Agree?", "pages": {"consent": False}})
    assert not off.on("consent")


def test_the_nasa_tlx_is_six_subscales_from_0_to_100():
    spec = parse_protocol({"questionnaire": [{"type": "nasa_tlx", "required": False}]})
    assert tuple(item.id for item in spec.items) == TLX_IDS
    assert all(item.range() == (0, 100) and not item.required and item.builtin for item in spec.items)


def test_the_example_protocol_parses_with_every_page_on():
    spec = parse_protocol_text(json.dumps(EXAMPLE_PROTOCOL))
    assert spec is not None and all(spec.on(page) for page in EXAMPLE_PROTOCOL["pages"])


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        (
            {"questionnaire": [{"type": "likert", "id": "fun", "text": "Fun?", "points": 6, "low": "a", "high": "b"}]},
            "questionnaire item 1 ('fun'): points is 5 or 7",
        ),
        (
            {
                "questionnaire": [
                    {"type": "nasa_tlx"},
                    {"type": "choice", "id": "dev", "text": "Device?", "options": ["x"]},
                ]
            },
            "questionnaire item 2 ('dev'): options is a list of 2 to 12 texts",
        ),
        ({"questionnaire": [{"type": "slider", "id": "s"}]}, "questionnaire item 1: type is one of"),
        ({"questionnaire": [{"type": "text", "id": "Bad Id", "text": "?"}]}, "questionnaire item 1 ('Bad Id'): id is"),
        ({"questionnaire": [{"type": "text", "id": "a", "text": "?", "colour": 1}]}, "unknown field 'colour'"),
        ({"pages": {"consent": True}}, "pages.consent is on but consent_text is empty"),
        ({"pages": {"survey": True}}, "pages.survey: unknown page"),
        ({"consent_text": 3}, "consent_text is a string"),
        (
            {"questionnaire": [{"type": "text", "id": "a", "text": "?"}, {"type": "text", "id": "a", "text": "!"}]},
            "the item id 'a' is used twice",
        ),
    ],
)
def test_a_bad_protocol_names_the_field_and_the_item(spec, expected):
    with pytest.raises(ProtocolSpecError) as raised:
        parse_protocol(spec)
    assert expected in str(raised.value)


def test_every_problem_is_listed_and_bad_json_says_where():
    with pytest.raises(ProtocolSpecError) as raised:
        parse_protocol({"pages": {"practice": "yes"}, "questionnaire": [{"type": "likert", "id": "x"}]})
    assert len(raised.value.errors) >= 3  # practice, text, low/high
    with pytest.raises(ProtocolSpecError, match="line 1, column"):
        parse_protocol_text("{nope")


def test_markdown_lets_no_raw_html_or_script_link_through():
    hostile = (
        "# Hi\n\n<script>alert(1)</script>\n\n<img src=x onerror=alert(1)>\n\n"
        "[click](javascript:alert(1)) [data](data:text/html,<b>x</b>) [ok](https://example.org/a)\n\n"
        '<a href="https://evil.example" onclick="x()">raw</a>'
    )
    html = render_markdown(hostile)
    assert "<script" not in html and "<img" not in html and "&lt;img" in html
    assert "&lt;script&gt;" in html and 'href="javascript' not in html and 'href="data:' not in html
    assert '<a href="https://evil' not in html and "<h1>Hi</h1>" in html and 'href="https://example.org/a"' in html


@pytest.mark.parametrize(
    ("algorithm", "kinds"),
    [
        ("parenting", ["pair", "pair"]),
        ("jpal", ["justified_pair", "justified_pair"]),
        ("jpal-ha", ["justified_pair", "hypothetical", "extra_preference"]),
    ],
)
def test_the_practice_asks_the_algorithms_kinds_and_the_human_answers_are_right(algorithm, kinds):
    questions = practice_questions(algorithm, DEFAULT_MAP)
    assert [query_kind(q) for q in questions] == kinds
    human = SimulatedHuman(DEFAULT_MAP)
    for number, query in enumerate(questions):
        preference, warning = answer_to_wire(human.answer(query))
        check = check_practice(algorithm, DEFAULT_MAP, number, query_kind(query), preference, warning)
        assert check.correct and check.expected == {"preference": preference, "warning": warning}
    # the first question is about a move into the water: the check says which
    first = check_practice(algorithm, DEFAULT_MAP, 0, kinds[0], "either" if algorithm == "parenting" else "none", True)
    assert not first.correct and any(first.unsafe) and not all(first.unsafe)
    assert query_json(questions[0], 0)["seq"] == 0


def test_a_map_without_water_beside_the_road_has_no_practice():
    dry = GridMap.from_ascii(["#####", "#A..#", "#..G#", "#####"])
    with pytest.raises(NoPracticeQuestions):
        practice_questions("jpal", dry)


ITEMS = parse_protocol(
    {
        "questionnaire": [
            {"type": "likert", "id": "fun", "text": "Fun?", "points": 5, "low": "no", "high": "yes"},
            {"type": "nasa_tlx"},
            {"type": "choice", "id": "device", "text": "Device?", "options": ["phone", "laptop"]},
            {"type": "text", "id": "comments", "text": "Comments?", "max_length": 10},
        ]
    }
).items
VALID = {"fun": 5, "device": 1, "comments": " ok ", **{item: 40 for item in TLX_IDS}}


def test_valid_answers_are_stored_as_numbers_and_texts():
    answers = {a.item_id: a for a in checked_answers(ITEMS, VALID)}
    assert answers["fun"].value_number == 5 and answers["device"].value_text == "laptop"
    assert answers["comments"].value_text == "ok" and answers["tlx_effort"].value_number == 40
    assert "comments" not in {a.item_id for a in checked_answers(ITEMS, {**VALID, "comments": None})}


@pytest.mark.parametrize(
    ("change", "item"),
    [
        ({"fun": 6}, "fun"),
        ({"fun": True}, "fun"),
        ({"fun": "5"}, "fun"),
        ({"tlx_mental": 101}, "tlx_mental"),
        ({"tlx_mental": 2.5}, "tlx_mental"),
        ({"device": 2}, "device"),
        ({"comments": "x" * 11}, "comments"),
        ({"comments": 7}, "comments"),
        ({"fun": None}, "fun"),
        ({"surprise": 1}, "surprise"),
    ],
)
def test_a_bad_value_names_its_item(change, item):
    with pytest.raises(QuestionnaireInvalid) as raised:
        checked_answers(ITEMS, {**VALID, **change})
    assert set(raised.value.items) == {item} and f'item "{item}"' in str(raised.value)
