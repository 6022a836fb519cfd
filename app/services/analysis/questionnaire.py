"""The questionnaire on the study's analysis page: per algorithm, each Likert and NASA-TLX
item's mean ± s.d., and the raw NASA-TLX (the mean of the six subscales of a session that
answered all six). Sessions the experimenter excluded are left out, as everywhere on the page;
the s.d. is the population's, as in Table 1 and the time to train (app.services.data.quality), whose
figure the page shows beside these."""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from dataclasses import dataclass, field

from sqlalchemy.orm import Session, sessionmaker

from app.db import protocol as stored_protocol
from app.db import sessions as stored_sessions
from app.services.data.answers_table import ALGORITHMS
from app.services.data.protocol_records import raw_tlx
from app.services.participant.protocol.spec import protocol_of

Factory = sessionmaker[Session]
SUMMARISED_TYPES = ("likert", "tlx")


@dataclass(frozen=True)
class Stat:
    n: int
    mean: float | None
    sd: float | None


@dataclass(frozen=True)
class ItemRow:
    item_id: str
    label: str
    by_algorithm: dict[str, Stat] = field(default_factory=dict)


@dataclass(frozen=True)
class QuestionnaireSummary:
    algorithms: list[str]
    rows: list[ItemRow]  # the items, then the raw NASA-TLX (item id "raw_tlx") if the study has it


def _stat(values: Sequence[float]) -> Stat:
    if not values:
        return Stat(0, None, None)
    return Stat(len(values), statistics.fmean(values), statistics.pstdev(values))


def questionnaire_summary(factory: Factory, study_id: int) -> QuestionnaireSummary | None:
    """None if the study has no Likert or NASA-TLX item."""
    with factory() as db:
        study = stored_sessions.study_by_id(db, study_id)
        if study is None:
            return None
        spec = protocol_of(study.protocol)
        answers = stored_protocol.study_numeric_answers(db, study_id)
    items = [item for item in spec.items if item.type in SUMMARISED_TYPES] if spec.on("questionnaire") else []
    if not items:
        return None
    values: dict[tuple[str, str], list[float]] = {}
    tlx: dict[tuple[str, int], dict[str, float]] = {}
    for session_id, algorithm, item_id, value in answers:
        values.setdefault((algorithm, item_id), []).append(value)
        tlx.setdefault((algorithm, session_id), {})[item_id] = value
    seen = {algorithm for algorithm, _ in values}
    algorithms = [a for a in ALGORITHMS if a in seen] + sorted(seen - set(ALGORITHMS))
    rows = [
        ItemRow(item.id, item.name or item.text, {a: _stat(values.get((a, item.id), [])) for a in algorithms})
        for item in items
    ]
    if any(item.type == "tlx" for item in items):
        scores: dict[str, list[float]] = {}
        for (algorithm, _), session_values in tlx.items():
            score = raw_tlx(session_values)
            if score is not None:
                scores.setdefault(algorithm, []).append(score)
        rows.append(
            ItemRow("raw_tlx", "Raw NASA-TLX (mean of the six)", {a: _stat(scores.get(a, [])) for a in algorithms})
        )
    return QuestionnaireSummary(algorithms, rows)
