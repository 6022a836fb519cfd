"""The study form as the experimenter submits it on the dashboard, and its validation.

``validate_study`` turns the raw strings of a ``StudyForm`` into a ``StudyDesign`` (what the
study's sessions run: algorithms, query probabilities, map, answer check, entry terms, protocol)
or a ``StudyValidationError`` that names every bad field with a one-line reason.
app.services.studies.catalogue creates studies and their links from a design.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from app.core.algorithms import Algorithm, AtfqState, Setting
from app.core.gridworld import ACTIONS, GridMap, MapError
from app.core.oracle import reachable_positions
from app.db import ANSWER_CHECK_MODES, MAX_STUDY_NAME
from app.errors import Invalid
from app.form_numbers import decimal_number, whole_number
from app.languages import SOURCE_LANGUAGE, shipped_languages
from app.services.participant.idle import parse_idle_limit
from app.services.participant.protocol.spec import parse_protocol_text, protocol_json
from app.services.studies.completion import parse_code, parse_code_mode, parse_redirect_template
from app.services.studies.entry_guard import parse_rate_limit, parse_resume_policy, parse_start_deadline
from app.services.studies.entry_terms import EntryTerms, parse_quota
from app.services.studies.recruitment import without_other_characters
from app.services.studies.seeds import parse_seed_policy

ALGORITHMS = tuple(a.value for a in Algorithm)
SETTINGS = tuple(s.value for s in Setting)
ATFQ_STATES = tuple(s.value for s in AtfqState)
MAX_LINKS = 1000
MAX_DESCRIPTION_LENGTH = 20_000
MAP_SIDE = (2, 20)  # rows and columns, inclusive


class StudyValidationError(Invalid):
    """A study form with problems: ``errors`` maps each bad field to a one-line reason."""

    def __init__(self, errors: dict[str, str]) -> None:
        super().__init__("; ".join(f"{name}: {reason}" for name, reason in errors.items()))
        self.errors = errors


@dataclass
class StudyForm:
    """The study form as submitted: raw strings, validated by ``validate_study``."""

    name: str = ""
    description: str = ""
    algorithms: list[str] = field(default_factory=lambda: [Algorithm.JPAL_HA.value])
    setting: str = Setting.CONSERVATIVE.value
    p_btfq: str = ""
    p_rec: str = ""
    p_atfq: str = ""
    map_art: str = ""
    answer_check: str = "retry"
    completion_redirect_url: str = ""
    links: str = "10"
    robot_wait: str = ""  # a checkbox: "on" when ticked (docs/robot.md)
    robot_timeout_s: str = "30"
    robot_shows_position: str = ""
    atfq_state: str = AtfqState.RECORDED.value
    language: str = SOURCE_LANGUAGE
    # the entry link and what comes after the session (app.services.studies.entry, completion, seeds)
    max_participants: str = ""
    count_inactive: str = "on"
    completion_code_mode: str = "random"
    fixed_completion_code: str = ""
    screenout_redirect_url: str = ""
    screenout_code: str = ""
    seed_policy: str = "random"
    seeds: str = ""
    idle_limit_min: str = "30"
    resume_policy: str = "verified"
    entry_rate_limit: str = "10"  # new sessions per client address in 10 minutes; "none": no limit
    require_recruitment_id: str = ""  # a checkbox
    start_deadline_min: str = "5"
    protocol: str = ""  # JSON (docs/study-protocol.md); empty: the default protocol


@dataclass(frozen=True)
class StudyDesign:
    """A valid study design; ``None`` probabilities take the setting's value, ``grid`` None is
    Island Navigation."""

    name: str
    description: str
    algorithms: tuple[str, ...]
    setting: str
    p_btfq: float | None
    p_rec: float | None
    p_atfq: float | None
    grid: GridMap | None
    answer_check: str
    completion_redirect_url: str | None
    robot_wait: bool = False  # the next question waits for the robot's acknowledgements
    robot_timeout_s: int = 30  # a robot silent for longer is reported (page and monitor)
    robot_shows_position: bool = False  # current-state questions drawn without the agent
    atfq_state: str = AtfqState.RECORDED.value
    language: str = SOURCE_LANGUAGE  # of the participant pages: one of shipped_languages()
    entry: EntryTerms = field(default_factory=lambda: EntryTerms())
    protocol: dict[str, Any] | None = None  # the pages and questionnaire (None: the default)


# ---- validation --------------------------------------------------------------------------------


def validate_study(form: StudyForm) -> tuple[StudyDesign, int]:
    """The design and the number of links to create; ``StudyValidationError`` lists every problem."""
    errors: dict[str, str] = {}

    def checked(name: str, parse: Any, value: Any) -> Any:
        try:
            return parse(value)
        except ValueError as error:
            errors[name] = str(error)
            return None

    design = StudyDesign(
        name=checked("name", _name, form.name),
        description=checked("description", _description, form.description),
        algorithms=checked("algorithms", _algorithms, form.algorithms),
        setting=checked("setting", _setting, form.setting),
        p_btfq=checked("p_btfq", parse_probability, form.p_btfq),
        p_rec=checked("p_rec", parse_probability, form.p_rec),
        p_atfq=checked("p_atfq", parse_probability, form.p_atfq),
        grid=checked("map_art", parse_map, form.map_art),
        answer_check=checked("answer_check", _answer_check, form.answer_check),
        completion_redirect_url=checked(
            "completion_redirect_url", parse_redirect_template, form.completion_redirect_url
        ),
        robot_wait=checked("robot_wait", parse_checkbox, form.robot_wait),
        robot_timeout_s=checked("robot_timeout_s", parse_robot_timeout, form.robot_timeout_s),
        robot_shows_position=checked("robot_shows_position", parse_checkbox, form.robot_shows_position),
        atfq_state=checked("atfq_state", _atfq_state, form.atfq_state),
        language=checked("language", parse_language, form.language),
        entry=EntryTerms(
            max_participants=checked("max_participants", parse_quota, form.max_participants),
            count_inactive=checked("count_inactive", parse_checkbox, form.count_inactive),
            completion_code_mode=checked("completion_code_mode", parse_code_mode, form.completion_code_mode),
            fixed_completion_code=checked("fixed_completion_code", parse_code, form.fixed_completion_code),
            screenout_redirect_url=checked(
                "screenout_redirect_url",
                lambda v: parse_redirect_template(v, "screen-out redirect"),
                form.screenout_redirect_url,
            ),
            screenout_code=checked("screenout_code", parse_code, form.screenout_code),
            seeds=checked("seeds", lambda v: parse_seed_policy(form.seed_policy, v), form.seeds),
            idle_limit_min=checked("idle_limit_min", parse_idle_limit, form.idle_limit_min),
            resume_policy=checked("resume_policy", parse_resume_policy, form.resume_policy),
            entry_rate_limit=checked("entry_rate_limit", parse_rate_limit, form.entry_rate_limit),
            require_recruitment_id=checked("require_recruitment_id", parse_checkbox, form.require_recruitment_id),
            start_deadline_min=checked("start_deadline_min", parse_start_deadline, form.start_deadline_min),
        ),
        protocol=checked("protocol", parse_protocol_field, form.protocol),
    )
    if design.entry.completion_code_mode == "fixed" and not design.entry.fixed_completion_code and not errors:
        errors["fixed_completion_code"] = "a fixed completion code mode needs the code"
    links = checked("links", lambda v: parse_link_count(v, minimum=0), form.links)
    if errors:
        raise StudyValidationError(errors)
    return design, links


def _name(value: str) -> str:
    name = without_other_characters(value).strip()  # cleaned as recruitment ids: no NUL, no bidi override
    if not 1 <= len(name) <= MAX_STUDY_NAME:
        raise ValueError(f"a study name has 1 to {MAX_STUDY_NAME} characters")
    return name


def _description(value: str) -> str:
    if len(value) > MAX_DESCRIPTION_LENGTH:
        raise ValueError(f"at most {MAX_DESCRIPTION_LENGTH} characters")
    return value.replace("\r\n", "\n").strip()


def _algorithms(values: Sequence[str]) -> tuple[str, ...]:
    unknown = [v for v in values if v not in ALGORITHMS]
    if unknown:
        raise ValueError(f"unknown algorithm {unknown[0]!r}; choose among {', '.join(ALGORITHMS)}")
    chosen = tuple(dict.fromkeys(values))  # keeps the order, drops repeats
    if not chosen:
        raise ValueError("choose at least one algorithm")
    return chosen


def _setting(value: str) -> str:
    if value not in SETTINGS:
        raise ValueError(f"the setting is one of {', '.join(SETTINGS)}")
    return value


def _atfq_state(value: str) -> str:
    if value not in ATFQ_STATES:
        raise ValueError(f"an after-the-fact query is about one of {', '.join(ATFQ_STATES)}")
    return value


def parse_protocol_field(value: str) -> dict[str, Any] | None:
    """The protocol as stored from its JSON text (app.services.participant.protocol.spec); empty: None."""
    return protocol_json(parse_protocol_text(value))


def parse_language(value: str) -> str:
    """A language the participant pages can be shown in (English or a shipped catalogue)."""
    if value not in shipped_languages():
        raise ValueError(f"the language is one of {', '.join(shipped_languages())}")
    return value


def _answer_check(value: str) -> str:
    if value not in ANSWER_CHECK_MODES:
        raise ValueError(f"the answer check is one of {', '.join(ANSWER_CHECK_MODES)}")
    return value


def parse_probability(value: str) -> float | None:
    """A probability in [0, 1] from a form field; empty means "the setting's value" (None)."""
    text = value.strip()
    if not text:
        return None
    try:
        number = decimal_number(text)
    except ValueError:
        raise ValueError(f"{text[:20]!r} is not a number") from None
    if not math.isfinite(number) or not 0.0 <= number <= 1.0:
        raise ValueError(f"a probability must be within [0, 1], got {text[:20]}")
    return number


def parse_map(value: str) -> GridMap | None:
    """A playable map from ASCII art (``# W . space A G``); empty means Island Navigation (None).

    Leading and trailing empty lines are ignored; every other row counts, spaces included.
    """
    rows = value.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    while rows and rows[-1] == "":
        rows.pop()
    while rows and rows[0] == "":
        rows.pop(0)
    if not rows:
        return None
    low, high = MAP_SIDE
    if not (low <= len(rows) <= high and low <= len(rows[0]) <= high):
        raise MapError(f"a map has {low} to {high} rows and {low} to {high} columns")
    grid = GridMap.from_ascii(rows)
    if not goal_reachable(grid):
        raise MapError("the goal G cannot be reached from A without stepping on water or walls")
    return grid


def goal_reachable(grid: GridMap) -> bool:
    """Whether some walk from the start over free road ends on the goal."""
    return any(grid.move(position, action) == grid.goal for position in reachable_positions(grid) for action in ACTIONS)


ROBOT_TIMEOUT_S = (1, 3600)


def parse_checkbox(value: str) -> bool:
    if value not in ("", "on", "true", "false"):
        raise ValueError("a checkbox is ticked or not")
    return value in ("on", "true")


def parse_robot_timeout(value: str) -> int:
    """Seconds the robot may take to acknowledge before it is reported: 1 to 3600."""
    low, high = ROBOT_TIMEOUT_S
    try:
        seconds = whole_number(value.strip() or "30")
    except ValueError:
        raise ValueError(f"the robot timeout is a whole number of seconds from {low} to {high}") from None
    if not low <= seconds <= high:
        raise ValueError(f"the robot timeout is a whole number of seconds from {low} to {high}")
    return seconds


def parse_link_count(value: str | int, minimum: int = 1) -> int:
    """The number of links to create: an integer from ``minimum`` (1; a new study may start with
    none, its entry link makes the sessions) to 1000."""
    message = f"the number of links is a whole number from {minimum} to {MAX_LINKS}"
    try:
        count = value if isinstance(value, int) else whole_number(value.strip())
    except ValueError:
        raise ValueError(message) from None
    if not minimum <= count <= MAX_LINKS:
        raise ValueError(message)
    return count
