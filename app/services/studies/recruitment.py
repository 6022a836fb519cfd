"""Recruitment ids: which platform sent a participant to the entry link, and under which id.

Recruiters append their participant's id to the study URL: Prolific ``PROLIFIC_PID`` (with
``STUDY_ID`` and ``SESSION_ID``), MTurk ``workerId`` (with ``assignmentId`` and ``hitId``), SONA
``survey_code`` (its ``%SURVEY_CODE%``), and any sign-up sheet a generic ``participant``. The first
of these present, in that order, names the session's platform and id.

Ids come from anyone who can edit a URL, so they are cleaned before they are stored: characters of
Unicode's "other" categories (control, format, surrogate, private-use, unassigned: newlines, tabs,
NUL, bidi overrides, zero-width ones) are removed, surrounding whitespace is stripped and the rest
is cut to ``MAX_PLATFORM_ID`` characters. Markup is kept as typed: every page renders it escaped
and the CSV export neutralises formula-like cells. An id that is empty after cleaning is no id.
"""

from __future__ import annotations

import unicodedata
from collections.abc import Mapping
from dataclasses import dataclass, field

from app.db import MAX_PLATFORM_ID

# (platform, the parameter carrying its participant id), in order of precedence
PLATFORM_ID_PARAMS: tuple[tuple[str, str], ...] = (
    ("prolific", "PROLIFIC_PID"),
    ("mturk", "workerId"),
    ("sona", "survey_code"),
    ("participant", "participant"),
)
# Every parameter stored with a session that came through the entry link (and usable in a
# redirect template as {NAME}); participant_id and PID are kept as per-session links kept them.
RECRUITMENT_PARAMS: tuple[str, ...] = (
    "PROLIFIC_PID",
    "STUDY_ID",
    "SESSION_ID",
    "workerId",
    "assignmentId",
    "hitId",
    "survey_code",
    "participant",
    "participant_id",
    "PID",
)


@dataclass(frozen=True)
class Recruitment:
    """Who arrived: the platform and id (both None without one) and the cleaned parameters."""

    platform: str | None = None
    platform_id: str | None = None
    params: dict[str, str] = field(default_factory=dict)


def without_other_characters(value: str) -> str:
    """``value`` without Unicode's "other" characters (control, format: NUL, newlines, bidi
    overrides, zero-width ones; surrogate, private-use, unassigned): what ids and names shown on
    pages and in exports are cleaned of."""
    return "".join(c for c in value if not unicodedata.category(c).startswith("C"))


def clean_value(value: str) -> str:
    """A recruitment value as stored: "other" characters removed, stripped, cut to length."""
    return without_other_characters(value).strip()[:MAX_PLATFORM_ID]


def recruitment_of(query: Mapping[str, str]) -> Recruitment:
    """The platform, id and recognised parameters of an arrival's query string."""
    params = {name: clean_value(query[name]) for name in RECRUITMENT_PARAMS if name in query}
    params = {name: value for name, value in params.items() if value}
    for platform, name in PLATFORM_ID_PARAMS:
        if name in params:
            return Recruitment(platform, params[name], params)
    return Recruitment(params=params)
