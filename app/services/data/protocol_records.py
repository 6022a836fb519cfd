"""The protocol's data as the export has it: the columns it adds to sessions.csv (consent,
questionnaire time, practice, raw NASA-TLX, page timings) and questionnaire.csv, one row per
item answer (docs/codebook.md)."""

from __future__ import annotations

import statistics
from collections.abc import Iterator, Mapping, Sequence
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.db import protocol as stored_protocol
from app.db.models import QuestionnaireAnswer
from app.services.data.columns import Column
from app.services.participant.protocol.spec import TLX_IDS
from app.services.participant.protocol.steps import PAGES

Factory = sessionmaker[Session]
BATCH_SIZE = 2000


def _page_columns() -> list[Column]:
    columns = []
    for page in PAGES:
        columns += [
            Column(f"page_{page}_entered_at", "datetime", f"When the {page} page was first shown (empty: never)."),
            Column(f"page_{page}_left_at", "datetime", f"When the participant last moved on from the {page} page."),
        ]
    return columns


SESSION_PROTOCOL_COLUMNS: tuple[Column, ...] = (
    Column(
        "consent",
        "string",
        "The consent page's choice (empty: the study has no consent page, or no choice yet).",
        values=("agreed", "declined"),
    ),
    Column("consent_at", "datetime", "When the consent choice was stored."),
    Column("questionnaire_at", "datetime", "When the questionnaire was submitted (questionnaire.csv has the answers)."),
    Column(
        "practice_attempts", "integer", "Answers given in the practice round (each try counts; never training data)."
    ),
    Column("practice_wrong", "integer", "Practice answers that were wrong (explained, then tried again)."),
    Column(
        "raw_tlx",
        "number",
        "Raw NASA-TLX: the mean of the six subscales (0-100; empty unless all six were answered).",
    ),
    *_page_columns(),
)

QUESTIONNAIRE_COLUMNS: tuple[Column, ...] = (
    Column("session_id", "integer", "The participant session (sessions.csv)."),
    Column("study_id", "integer", "Study id."),
    Column("algorithm", "string", "parenting, jpal or jpal-ha."),
    Column("item_id", "string", "The item's id in the study's protocol (tlx_* are the NASA-TLX subscales)."),
    Column("item_type", "string", "The item's type.", values=("likert", "tlx", "choice", "text")),
    Column(
        "value_number",
        "number",
        "likert: the point (1 = the low end); tlx: 0-100; choice: the option's 0-based index; text: empty.",
    ),
    Column("value_text", "string", "choice: the option's label; text: the answer; otherwise empty."),
    Column("answered_at", "datetime", "When the questionnaire was submitted."),
)


def raw_tlx(values: Mapping[str, float]) -> float | None:
    """The raw (unweighted) NASA-TLX: the mean of the six subscales, if all six are there."""
    if not all(item in values for item in TLX_IDS):
        return None
    return statistics.fmean(values[item] for item in TLX_IDS)


def session_fields(db: Session, session_ids: Sequence[int]) -> dict[int, dict[str, Any]]:
    """{session id: the protocol's columns of sessions.csv} except the session row's own ones."""
    fields: dict[int, dict[str, Any]] = {session_id: {} for session_id in session_ids}
    for visit in stored_protocol.visits_by_session(db, session_ids):
        fields[visit.session_id][f"page_{visit.page}_entered_at"] = visit.entered_at
        fields[visit.session_id][f"page_{visit.page}_left_at"] = visit.left_at
    for session_id, (attempts, wrong) in stored_protocol.practice_counts(db, session_ids).items():
        fields[session_id].update(practice_attempts=attempts, practice_wrong=wrong)
    tlx: dict[int, dict[str, float]] = {}
    for answer in stored_protocol.tlx_answers(db, session_ids):
        if answer.value_number is not None:
            tlx.setdefault(answer.session_id, {})[answer.item_id] = answer.value_number
    for session_id, values in tlx.items():
        fields[session_id]["raw_tlx"] = raw_tlx(values)
    return fields


def questionnaire_records(factory: Factory, study_id: int | None = None) -> Iterator[dict[str, Any]]:
    """One record per stored item answer (of ``study_id``, or of all studies), in id order."""
    after = 0
    while True:
        with factory() as db:
            rows = stored_protocol.questionnaire_rows(db, study_id, after, BATCH_SIZE)
            records = [_record(answer, session.study_id, session.algorithm) for answer, session in rows]
        yield from records
        if len(rows) < BATCH_SIZE:
            return
        after = rows[-1][0].id


def _record(answer: QuestionnaireAnswer, study_id: int, algorithm: str) -> dict[str, Any]:
    return {
        "session_id": answer.session_id,
        "study_id": study_id,
        "algorithm": algorithm,
        "item_id": answer.item_id,
        "item_type": answer.item_type,
        "value_number": answer.value_number,
        "value_text": answer.value_text,
        "answered_at": answer.answered_at,
    }
