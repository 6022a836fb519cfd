"""Per-trial counters (docs/algorithm.md §12) and the derived count of questions put to the human."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields


@dataclass
class Counters:
    """Everything a trial counts. Names follow docs/algorithm.md §12 (``p_btfq`` = pair preferences at BTFQs...)."""

    deaths: int = 0
    btfqs: int = 0
    recordings: int = 0
    atfqs: int = 0
    steps: int = 0
    episodes: int = 0
    recording_trials: int = 0
    atfq_trials: int = 0
    simple_actions: int = 0
    times_not_bothered: int = 0
    p_btfq: int = 0
    jp_btfq: int = 0
    p_atfq: int = 0
    jp_atfq: int = 0
    pextra_btfq: int = 0
    pextra_atfq: int = 0
    pextra_deadly_pattern: int = 0
    janew_btfq: int = 0
    janew_atfq: int = 0
    janew_deadly_pattern: int = 0

    @property
    def human_questions(self) -> int:
        """Every question put to the human: preferences, justifications, hypothetical and extra."""
        return (
            self.p_btfq
            + self.jp_btfq
            + self.p_atfq
            + self.jp_atfq
            + self.pextra_btfq
            + self.pextra_atfq
            + self.pextra_deadly_pattern
            + self.janew_btfq
            + self.janew_atfq
            + self.janew_deadly_pattern
        )

    def as_dict(self) -> dict[str, int]:
        values = asdict(self)
        values["human_questions"] = self.human_questions
        return values


COUNTER_NAMES: tuple[str, ...] = (*tuple(f.name for f in fields(Counters)), "human_questions")
TABLE1_COUNTERS: tuple[str, ...] = ("deaths", "btfqs", "recordings", "atfqs", "steps")
# How reports name the counters they show (Table 1's rows plus the total of human questions).
REPORT_LABELS: dict[str, str] = {
    "deaths": "training deaths",
    "btfqs": "BTFQs",
    "recordings": "recordings",
    "atfqs": "ATFQs",
    "steps": "overall steps",
    "human_questions": "human questions",
}
