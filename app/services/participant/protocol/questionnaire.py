"""A submitted questionnaire checked against the study's items: every value of the right type
and in range, every required item answered, no item the questionnaire does not have. The error
names each item at fault (``item "id": reason``), which the page shows next to the item."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from app.errors import Invalid
from app.languages import N_
from app.services.participant.protocol.spec import Item

# The reasons named per item. static/questionnaire.js shows each next to its item in the page's
# language: it matches the reason against these messages (a parameter matches any text).
NO_SUCH_ITEM = N_("this questionnaire has no such item")
NEEDS_ANSWER = N_("this item needs an answer")
TEXT_EXPECTED = N_("a text is expected")
TEXT_TOO_LONG = N_("at most %(n)s characters of text")
NUMBER_EXPECTED = N_("a whole number from %(low)s to %(high)s is expected")


class QuestionnaireInvalid(Invalid):
    """Values that do not fit their items; ``items`` maps each item id at fault to the reason."""

    def __init__(self, problems: dict[str, str]) -> None:
        super().__init__("; ".join(f'item "{item}": {reason}' for item, reason in problems.items()))
        self.items = problems


@dataclass(frozen=True)
class ItemAnswer:
    """The answer to one item, as stored: a number and/or a text."""

    item_id: str
    item_type: str
    value_number: float | None
    value_text: str | None


def checked_answers(items: Sequence[Item], values: Mapping[str, Any]) -> list[ItemAnswer]:
    """The answers to store; ``QuestionnaireInvalid`` names every item at fault."""
    by_id = {item.id: item for item in items}
    problems: dict[str, str] = {}
    for unknown in values:
        if unknown not in by_id:
            problems[str(unknown)[:40]] = NO_SUCH_ITEM
    answers = []
    for item in items:
        value = values.get(item.id)
        if value is None or (isinstance(value, str) and not value.strip()):
            if item.required:
                problems[item.id] = NEEDS_ANSWER
            continue
        try:
            answers.append(_answer(item, value))
        except ValueError as error:
            problems[item.id] = str(error)
    if problems:
        raise QuestionnaireInvalid(problems)
    return answers


def _answer(item: Item, value: Any) -> ItemAnswer:
    span = item.range()
    if span is None:  # free text
        if not isinstance(value, str):
            raise ValueError(TEXT_EXPECTED)
        text = value.strip()
        assert item.max_length is not None
        if len(text) > item.max_length or not all(c.isprintable() or c in "\n\t" for c in text):
            raise ValueError(TEXT_TOO_LONG % {"n": item.max_length})
        return ItemAnswer(item.id, item.type, None, text)
    low, high = span
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ValueError(NUMBER_EXPECTED % {"low": low, "high": high})
    label = item.options[value] if item.type == "choice" else None
    return ItemAnswer(item.id, item.type, float(value), label)


def same_answers(stored: Sequence[ItemAnswer], submitted: Sequence[ItemAnswer]) -> bool:
    """Whether a repeated submit carries exactly the stored answers (then it is a repeat)."""
    return sorted(stored, key=lambda a: a.item_id) == sorted(submitted, key=lambda a: a.item_id)
