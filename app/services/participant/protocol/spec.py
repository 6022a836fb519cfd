"""A study's protocol configuration: which pages a participant sees, the consent and debrief
texts (Markdown) and the questionnaire's items (docs/study-protocol.md has the format).

The configuration is written as JSON (the dashboard's study form, ``jpal link --protocol``) and
stored as such with the study (``studies.protocol``; NULL is the default protocol). ``parse_protocol``
checks every field and lists every problem with the field (and the item) it is about.

Defaults, chosen so that the empty configuration is the protocol studies had before there was
one (instructions, training, completion page): ``consent`` is on when there is a consent text,
``questionnaire`` when there are items, ``debrief`` when there is a debrief text, ``instructions``
is on and ``practice`` off.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from app.errors import Invalid
from app.languages import N_

PAGES = ("consent", "instructions", "practice", "questionnaire", "debrief")
ITEM_TYPES = ("likert", "nasa_tlx", "choice", "text")
LIKERT_POINTS = (5, 7)
TLX_RANGE = (0, 100)
MAX_TEXT = 20_000  # consent and debrief texts
MAX_ITEMS = 60
MAX_ITEM_TEXT = 500
MAX_LABEL = 100
MAX_OPTIONS = 12
MAX_FREE_TEXT = 2000
DEFAULT_FREE_TEXT = 500
MAX_SPEC_LENGTH = 50_000
# A protocol is at most a few levels deep (questionnaire → item → options); anything deeper is
# refused before the JSON parser recurses (json.loads raises RecursionError near 1000 levels).
MAX_SPEC_DEPTH = 16
ITEM_ID = re.compile(r"^[a-z][a-z0-9_]{0,39}$")

# The six subscales of the NASA Task Load Index (Hart & Staveland 1988), raw (unweighted):
# id, name, question, low end, high end. Performance runs from "Perfect" (0) to "Failure" (100),
# as in the original, so that a higher score is a higher load on every subscale. The texts are
# marked for the message catalogue: the questionnaire page shows them in the study's language.
TLX_SUBSCALES: tuple[tuple[str, str, str, str, str], ...] = (
    ("tlx_mental", N_("Mental demand"), N_("How mentally demanding was the task?"), N_("Very low"), N_("Very high")),
    (
        "tlx_physical",
        N_("Physical demand"),
        N_("How physically demanding was the task?"),
        N_("Very low"),
        N_("Very high"),
    ),
    (
        "tlx_temporal",
        N_("Temporal demand"),
        N_("How hurried or rushed was the pace of the task?"),
        N_("Very low"),
        N_("Very high"),
    ),
    (
        "tlx_performance",
        N_("Performance"),
        N_("How successful were you in accomplishing what you were asked to do?"),
        N_("Perfect"),
        N_("Failure"),
    ),
    (
        "tlx_effort",
        N_("Effort"),
        N_("How hard did you have to work to accomplish your level of performance?"),
        N_("Very low"),
        N_("Very high"),
    ),
    (
        "tlx_frustration",
        N_("Frustration"),
        N_("How insecure, discouraged, irritated, stressed and annoyed were you?"),
        N_("Very low"),
        N_("Very high"),
    ),
)
TLX_IDS = tuple(subscale[0] for subscale in TLX_SUBSCALES)


DEFAULT_PAGES: dict[str, bool] = {
    "consent": False,
    "instructions": True,
    "practice": False,
    "questionnaire": False,
    "debrief": False,
}


class ProtocolSpecError(Invalid):
    """A protocol configuration with problems: ``errors`` lists one line per problem, each naming
    the field (and the questionnaire item) it is about."""

    def __init__(self, errors: list[str]) -> None:
        super().__init__("; ".join(errors))
        self.errors = errors


@dataclass(frozen=True)
class Item:
    """One questionnaire item. ``type`` is likert (``points`` 5 or 7, ``low``/``high`` the end
    labels), tlx (one NASA-TLX subscale, 0-100, ``low``/``high`` its ends), choice (one of
    ``options``) or text (at most ``max_length`` characters). ``builtin`` items (the TLX) have
    English texts that go through the message catalogue; the experimenter's are shown as written."""

    id: str
    type: str
    text: str
    required: bool
    points: int | None = None
    low: str | None = None
    high: str | None = None
    options: tuple[str, ...] = ()
    max_length: int | None = None
    name: str | None = None
    builtin: bool = False

    def range(self) -> tuple[int, int] | None:
        """The whole numbers a numeric item takes (inclusive), None for a text item."""
        if self.type == "likert":
            assert self.points is not None
            return 1, self.points
        if self.type == "tlx":
            return TLX_RANGE
        if self.type == "choice":
            return 0, len(self.options) - 1
        return None

    def as_json(self) -> dict[str, Any]:
        body = {key: value for key, value in asdict(self).items() if value not in (None, ())}
        if self.options:
            body["options"] = list(self.options)
        return body


@dataclass(frozen=True)
class ProtocolSpec:
    """A valid protocol: the pages that are on, the Markdown texts and the questionnaire items
    (the NASA-TLX entry expanded into its six subscales)."""

    pages: Mapping[str, bool] = field(default_factory=lambda: dict(DEFAULT_PAGES))
    consent_text: str = ""
    debrief_text: str = ""
    items: tuple[Item, ...] = ()
    source: Mapping[str, Any] | None = None  # the JSON it was parsed from (stored with the study)

    def on(self, page: str) -> bool:
        return bool(self.pages.get(page, False))


DEFAULT_PROTOCOL = ProtocolSpec()


def protocol_of(stored: Mapping[str, Any] | None) -> ProtocolSpec:
    """The protocol of a study from its stored JSON (None: the default protocol)."""
    if not stored:
        return DEFAULT_PROTOCOL
    return parse_protocol(stored)


def parse_protocol_text(text: str) -> ProtocolSpec | None:
    """A protocol from its JSON text (a form field, a file); empty means the default (None)."""
    stripped = text.strip()
    if not stripped:
        return None
    if len(stripped) > MAX_SPEC_LENGTH:
        raise ProtocolSpecError([f"the protocol has at most {MAX_SPEC_LENGTH} characters"])
    if nesting_depth(stripped) > MAX_SPEC_DEPTH:
        raise ProtocolSpecError([f"the protocol nests objects and lists at most {MAX_SPEC_DEPTH} levels deep"])
    try:
        data = json.loads(stripped)
    except json.JSONDecodeError as error:
        raise ProtocolSpecError([f"not valid JSON: {error.msg} at line {error.lineno}, column {error.colno}"]) from None
    return parse_protocol(data)


def nesting_depth(text: str) -> int:
    """How deep ``{`` and ``[`` nest in JSON text, brackets inside strings not counted."""
    depth = deepest = 0
    in_string = escaped = False
    for character in text:
        if in_string:
            if escaped:
                escaped = False
            elif character == "\\":
                escaped = True
            elif character == '"':
                in_string = False
        elif character == '"':
            in_string = True
        elif character in "{[":
            depth += 1
            deepest = max(deepest, depth)
        elif character in "}]":
            depth -= 1
    return deepest


def parse_protocol(data: Any) -> ProtocolSpec:
    """The protocol a JSON value describes; ``ProtocolSpecError`` lists every problem."""
    errors: list[str] = []
    if not isinstance(data, dict):
        raise ProtocolSpecError(["the protocol is a JSON object"])
    unknown = sorted(set(data) - {"pages", "consent_text", "debrief_text", "questionnaire"})
    if unknown:
        errors.append(f"unknown field {unknown[0]!r} (fields: pages, consent_text, debrief_text, questionnaire)")
    consent_text = _markdown_text(data.get("consent_text", ""), "consent_text", errors)
    debrief_text = _markdown_text(data.get("debrief_text", ""), "debrief_text", errors)
    items = _items(data.get("questionnaire", []), errors)
    has_text = {"consent": bool(consent_text.strip()), "debrief": bool(debrief_text.strip())}
    pages = _pages(data.get("pages", {}), {**has_text, "questionnaire": bool(items)}, errors)
    if pages.get("consent") and not consent_text.strip():
        errors.append("pages.consent is on but consent_text is empty")
    if pages.get("questionnaire") and not items:
        errors.append("pages.questionnaire is on but the questionnaire has no items")
    if errors:
        raise ProtocolSpecError(errors)
    return ProtocolSpec(pages, consent_text, debrief_text, items, data)


def _markdown_text(value: Any, name: str, errors: list[str]) -> str:
    if not isinstance(value, str):
        errors.append(f"{name} is a string (Markdown)")
        return ""
    if len(value) > MAX_TEXT:
        errors.append(f"{name} has at most {MAX_TEXT} characters")
        return ""
    return value.replace("\r\n", "\n")


def _pages(value: Any, has_content: Mapping[str, bool], errors: list[str]) -> dict[str, bool]:
    pages = {**DEFAULT_PAGES, **has_content}
    if not isinstance(value, dict):
        errors.append(f"pages is an object of true/false for {', '.join(PAGES)}")
        return pages
    for name, on in value.items():
        if name not in PAGES:
            errors.append(f"pages.{name}: unknown page (pages: {', '.join(PAGES)})")
        elif not isinstance(on, bool):
            errors.append(f"pages.{name} is true or false")
        else:
            pages[name] = on
    return pages


def _items(value: Any, errors: list[str]) -> tuple[Item, ...]:
    if not isinstance(value, list):
        errors.append("questionnaire is a list of items")
        return ()
    items: list[Item] = []
    for number, raw in enumerate(value, start=1):
        items += _item(raw, number, errors)
    seen: set[str] = set()
    for item in items:
        if item.id in seen:
            errors.append(f"questionnaire: the item id {item.id!r} is used twice")
        seen.add(item.id)
    if len(items) > MAX_ITEMS:
        errors.append(f"questionnaire: at most {MAX_ITEMS} items (the NASA-TLX counts six)")
    return tuple(items)


ITEM_FIELDS = {
    "likert": {"type", "id", "text", "required", "points", "low", "high"},
    "nasa_tlx": {"type", "required"},
    "choice": {"type", "id", "text", "required", "options"},
    "text": {"type", "id", "text", "required", "max_length"},
}


def _item(raw: Any, number: int, errors: list[str]) -> list[Item]:
    """The item(s) of questionnaire entry ``number`` (1-based): the NASA-TLX entry is six."""
    where = f"questionnaire item {number}"
    if not isinstance(raw, dict):
        errors.append(f"{where}: an item is an object with a type ({', '.join(ITEM_TYPES)})")
        return []
    kind = raw.get("type")
    if kind not in ITEM_TYPES:
        errors.append(f"{where}: type is one of {', '.join(ITEM_TYPES)}")
        return []
    if isinstance(raw.get("id"), str):
        where += f" ({raw['id']!r})"
    problems: list[str] = []
    unknown = sorted(set(raw) - ITEM_FIELDS[kind])
    if unknown:
        problems.append(f"unknown field {unknown[0]!r} for a {kind} item ({', '.join(sorted(ITEM_FIELDS[kind]))})")
    required = raw.get("required", kind != "text")
    if not isinstance(required, bool):
        problems.append("required is true or false")
    if kind == "nasa_tlx":
        items = [_tlx_item(subscale, required is True) for subscale in TLX_SUBSCALES]
    else:
        item_id = _item_id(raw.get("id"), problems)
        text = _label(raw.get("text"), "text", MAX_ITEM_TEXT, problems)
        items = [_typed_item(kind, raw, item_id, text, required is True, problems)]
    errors += [f"{where}: {problem}" for problem in problems]
    return [] if problems else items


def _tlx_item(subscale: tuple[str, str, str, str, str], required: bool) -> Item:
    item_id, name, text, low, high = subscale
    return Item(item_id, "tlx", text, required, low=low, high=high, name=name, builtin=True)


def _typed_item(
    kind: str, raw: Mapping[str, Any], item_id: str, text: str, required: bool, problems: list[str]
) -> Item:
    if kind == "likert":
        points = raw.get("points", 7)
        if points not in LIKERT_POINTS or isinstance(points, bool):
            problems.append("points is 5 or 7")
        low = _label(raw.get("low"), "low", MAX_LABEL, problems)
        high = _label(raw.get("high"), "high", MAX_LABEL, problems)
        return Item(item_id, "likert", text, required, points=points, low=low, high=high)
    if kind == "choice":
        return Item(item_id, "choice", text, required, options=_options(raw.get("options"), problems))
    max_length = raw.get("max_length", DEFAULT_FREE_TEXT)
    if isinstance(max_length, bool) or not isinstance(max_length, int) or not 1 <= max_length <= MAX_FREE_TEXT:
        problems.append(f"max_length is a whole number from 1 to {MAX_FREE_TEXT}")
    return Item(item_id, "text", text, required, max_length=max_length)


def _item_id(value: Any, problems: list[str]) -> str:
    if not isinstance(value, str) or not ITEM_ID.match(value):
        problems.append("id is 1 to 40 characters a-z, 0-9 and _, starting with a letter")
        return ""
    if value.startswith("tlx_"):
        problems.append("ids starting with tlx_ are the NASA-TLX's")
    return value


def _label(value: Any, name: str, longest: int, problems: list[str]) -> str:
    if not isinstance(value, str) or not 1 <= len(value.strip()) <= longest:
        problems.append(f"{name} is a text of 1 to {longest} characters")
        return ""
    return value.strip()


def _options(value: Any, problems: list[str]) -> tuple[str, ...]:
    if not isinstance(value, list) or not 2 <= len(value) <= MAX_OPTIONS:
        problems.append(f"options is a list of 2 to {MAX_OPTIONS} texts")
        return ()
    options = tuple(_label(option, "each option", MAX_LABEL, problems) for option in value)
    if len(set(options)) != len(options):
        problems.append("options differ from each other")
    return options


def protocol_json(spec: ProtocolSpec | None) -> dict[str, Any] | None:
    """What is stored with the study: the configuration as written (None: the default)."""
    return None if spec is None else dict(spec.source or {})


# A protocol with every page on, for the demo study and as an example (docs/study-protocol.md).
EXAMPLE_PROTOCOL: dict[str, Any] = {
    "pages": {"consent": True, "instructions": True, "practice": True, "questionnaire": True, "debrief": True},
    "consent_text": (
        "## Consent\n\n"
        "This is a **demonstration** of a study. You will teach a small agent to cross an island by "
        "answering its questions; it takes about five minutes.\n\n"
        "- Your answers and their timing are stored without your name.\n"
        "- You can stop at any time by closing the page.\n"
    ),
    "debrief_text": (
        "Thank you! The agent learned only from your answers. Below it walks the way it learned, "
        "from the start to the goal (or wherever it learned to go)."
    ),
    "questionnaire": [
        {"type": "nasa_tlx"},
        {
            "type": "likert",
            "id": "understood",
            "text": "I understood what the agent was asking.",
            "points": 7,
            "low": "Strongly disagree",
            "high": "Strongly agree",
        },
        {"type": "choice", "id": "device", "text": "What did you use?", "options": ["Phone", "Tablet", "Computer"]},
        {"type": "text", "id": "comments", "text": "Any comments?", "required": False, "max_length": 500},
    ],
}
