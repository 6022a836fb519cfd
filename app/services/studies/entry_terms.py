"""A study's terms of entry, as the experimenter sets them on the study form: the quota, whether
sessions that ended unfinished count, the completion code mode, the screen-out redirect and code,
the seed policy and the idle limit, and what guards the entry link: the resume policy, the rate of
new sessions per client, whether a recruitment id is required and the start deadline
(docs/running-a-study.md, app.services.studies.entry_guard)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from app.form_numbers import whole_number
from app.services.studies.entry_guard import DEFAULT_RATE_LIMIT, DEFAULT_RESUME_POLICY, DEFAULT_START_DEADLINE_MIN
from app.services.studies.seeds import SeedPolicy

MAX_QUOTA = 100_000


def parse_quota(value: str) -> int | None:
    """The maximum number of participants: a whole number from 1 to 100000; empty means none."""
    text = value.strip()
    if not text:
        return None
    try:
        quota = whole_number(text)
    except ValueError:
        raise ValueError(f"the maximum number of participants is a whole number from 1 to {MAX_QUOTA}") from None
    if not 1 <= quota <= MAX_QUOTA:
        raise ValueError(f"the maximum number of participants is a whole number from 1 to {MAX_QUOTA}")
    return quota


@dataclass(frozen=True)
class EntryTerms:
    """Valid terms (``StudyDesign.entry``); the defaults are a study's before the entry link."""

    max_participants: int | None = None
    count_inactive: bool = True
    completion_code_mode: str = "random"
    fixed_completion_code: str | None = None
    screenout_redirect_url: str | None = None
    screenout_code: str | None = None
    seeds: SeedPolicy = field(default_factory=lambda: SeedPolicy("random"))
    idle_limit_min: int = 30
    resume_policy: str = DEFAULT_RESUME_POLICY
    entry_rate_limit: int = DEFAULT_RATE_LIMIT  # 0: no limit
    require_recruitment_id: bool = False
    start_deadline_min: int = DEFAULT_START_DEADLINE_MIN

    def columns(self) -> dict[str, Any]:
        """The ``Study`` columns these terms fill."""
        return {
            "max_participants": self.max_participants,
            "count_inactive": self.count_inactive,
            "completion_code_mode": self.completion_code_mode,
            "fixed_completion_code": self.fixed_completion_code,
            "screenout_redirect_url": self.screenout_redirect_url,
            "screenout_code": self.screenout_code,
            "seed_policy": self.seeds.policy,
            "seed_list": list(self.seeds.seeds) or None,
            "idle_limit_min": self.idle_limit_min,
            "resume_policy": self.resume_policy,
            "entry_rate_limit": self.entry_rate_limit,
            "require_recruitment_id": self.require_recruitment_id,
            "start_deadline_min": self.start_deadline_min,
        }
