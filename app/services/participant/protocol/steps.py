"""The participant's walk through the protocol, stored: the consent choice, when each page was
entered and left, the practice attempts and the questionnaire (docs/study-protocol.md).

Each call reads the session by its token, locks its row (a writer that checks and then changes,
see app.db.locking) and commits before it replies. Repeats are harmless: the same consent choice
or the same questionnaire again gets the same reply, a different one a conflict.

``step`` says where the participant is, so a reload resumes at the right page:
consent (not answered yet) → declined (said no) → instructions → practice → training →
questionnaire → debrief, skipping the pages the study leaves out.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.core.gridworld import GridMap
from app.db import protocol as stored_protocol
from app.db import sessions as stored_sessions
from app.db.models import PageVisit, ParticipantSession, PracticeAnswer, QuestionnaireAnswer, Study, utc_now
from app.errors import Conflict, Invalid
from app.services.participant import SessionNotFound, hash_token
from app.services.participant.protocol import practice as practice_round
from app.services.participant.protocol.markdown import render_markdown
from app.services.participant.protocol.questionnaire import ItemAnswer, checked_answers, same_answers
from app.services.participant.protocol.spec import ProtocolSpec, protocol_of
from app.services.participant.submission import MAX_RESPONSE_MS
from app.services.participant.wire import WireError

PAGES = ("consent", "instructions", "practice", "training", "questionnaire", "debrief")
STEPS = ("consent", "declined", "instructions", "practice", "training", "questionnaire", "debrief")
CONSENT_CHOICES = ("agreed", "declined")
VISIT_EVENTS = ("entered", "left")
MAX_PRACTICE_ATTEMPTS = 50  # per question; later attempts are checked but not stored
Factory = sessionmaker[Session]


class ProtocolConflict(Conflict):
    """The request does not fit where the participant is in the protocol."""


class InvalidProtocolRequest(Invalid):
    """A page, choice or practice answer that is not one of the allowed ones."""


@dataclass(frozen=True)
class Walk:
    """A session with its study and protocol, read (and locked) in one transaction."""

    db: Session
    session: ParticipantSession
    study: Study
    spec: ProtocolSpec


@contextmanager
def _walk(factory: Factory, token: str, *, write: bool) -> Iterator[Walk]:
    with factory() as db, db.begin():
        participant_session = stored_sessions.session_by_token_hash(db, hash_token(token), lock=write)
        if participant_session is None:
            raise SessionNotFound("no session has this link")
        study = stored_sessions.study_by_id(db, participant_session.study_id)
        assert study is not None
        yield Walk(db, participant_session, study, protocol_of(study.protocol))


# ---- reading ----------------------------------------------------------------------------------


def protocol_state(factory: Factory, token: str) -> dict[str, Any]:
    """Where the participant is and what the protocol's pages need (docs/participant-api.md)."""
    with _walk(factory, token, write=False) as walk:
        return _state(walk)


def _state(walk: Walk) -> dict[str, Any]:
    ps, spec = walk.session, walk.spec
    left = {visit.page for visit in stored_protocol.visits_of(walk.db, ps.id) if visit.left_at is not None}
    questions = _practice(ps, spec)
    pages = {page: spec.on(page) for page in ("consent", "instructions", "questionnaire", "debrief")}
    pages["practice"] = bool(questions)
    return {
        "step": _step(ps, pages, left),
        "pages": pages,
        "consent": ps.consent_choice,
        "consent_at": _iso(ps.consent_at),
        "questionnaire_at": _iso(ps.questionnaire_at),
        "practice": questions,
    }


def _step(ps: ParticipantSession, pages: Mapping[str, bool], left: set[str]) -> str:
    if ps.consent_choice == "declined":
        return "declined"
    if pages["consent"] and ps.consent_choice is None:
        return "consent"
    if ps.status == "finished":
        return "questionnaire" if pages["questionnaire"] and ps.questionnaire_at is None else "debrief"
    if ps.status != "created" or ps.answers_count > 0:
        return "training"
    for page in ("instructions", "practice"):
        if pages[page] and page not in left:
            return page
    return "training"


def _practice(ps: ParticipantSession, spec: ProtocolSpec) -> list[dict[str, Any]]:
    if not spec.on("practice"):
        return []
    try:
        return practice_round.practice_json(ps.algorithm, _grid(ps))
    except practice_round.NoPracticeQuestions:
        return []  # a map without the cells the script needs: no practice round


def _grid(ps: ParticipantSession) -> GridMap:
    return GridMap.from_ascii(ps.map_art.split("\n"))


def _iso(value: datetime | None) -> str | None:
    if value is None:
        return None
    return (value if value.tzinfo else value.replace(tzinfo=UTC)).isoformat()


def page_texts(factory: Factory, token: str) -> dict[str, Any]:
    """What the participant page's templates need: the pages that are on, the consent and
    debrief texts as safe HTML, and the questionnaire's items."""
    with _walk(factory, token, write=False) as walk:
        spec = walk.spec
        return {
            "protocol_pages": {page: spec.on(page) for page in ("consent", "instructions", "questionnaire", "debrief")},
            "consent_html": render_markdown(spec.consent_text) if spec.on("consent") else "",
            "debrief_html": render_markdown(spec.debrief_text) if spec.on("debrief") else "",
            "questionnaire_items": [item.as_json() for item in spec.items] if spec.on("questionnaire") else [],
        }


# ---- consent ----------------------------------------------------------------------------------


def give_consent(factory: Factory, token: str, choice: str) -> dict[str, Any]:
    """Store "agreed" or "declined" with its time (a decline ends the session: ``declined``)."""
    if choice not in CONSENT_CHOICES:
        raise InvalidProtocolRequest(f"choice is one of {', '.join(CONSENT_CHOICES)}")
    with _walk(factory, token, write=True) as walk:
        ps = walk.session
        if not walk.spec.on("consent"):
            raise ProtocolConflict("this study has no consent page")
        if ps.consent_choice is not None and ps.consent_choice != choice:
            raise ProtocolConflict(f"consent was already {ps.consent_choice}")
        if ps.consent_choice is None:
            if ps.status != "created":
                raise ProtocolConflict(f"this session is {ps.status}; its consent cannot change")
            ps.consent_choice, ps.consent_at = choice, utc_now()
            if choice == "declined":
                ps.status = "declined"
            walk.db.flush()
        return _state(walk)


# ---- page visits ------------------------------------------------------------------------------


def record_visit(factory: Factory, token: str, page: str, event: str) -> dict[str, Any]:
    """Store that the participant entered (the first time counts) or left (the last time
    counts) ``page``."""
    if page not in PAGES:
        raise InvalidProtocolRequest(f"page is one of {', '.join(PAGES)}")
    if event not in VISIT_EVENTS:
        raise InvalidProtocolRequest(f"event is one of {', '.join(VISIT_EVENTS)}")
    with _walk(factory, token, write=True) as walk:
        now = utc_now()
        visit = stored_protocol.visit(walk.db, walk.session.id, page)
        if visit is None:
            visit = PageVisit(session_id=walk.session.id, page=page, entered_at=now)
            stored_protocol.add(walk.db, visit)
        if event == "left":
            visit.left_at = now
        return {"page": page, "entered_at": _iso(visit.entered_at), "left_at": _iso(visit.left_at)}


# ---- practice ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class PracticeAttempt:
    """An answer to a practice question as the client sent it."""

    question: int
    kind: str
    preference: str | None = None
    warning: bool | None = None
    response_ms: int = 0


def practice_answer(factory: Factory, token: str, attempt: PracticeAttempt) -> dict[str, Any]:
    """Check a practice answer and store it as a practice attempt (never as the agent's)."""
    if not 0 <= attempt.response_ms <= MAX_RESPONSE_MS:
        raise InvalidProtocolRequest(f"response_ms must be between 0 and {MAX_RESPONSE_MS}")
    with _walk(factory, token, write=True) as walk:
        ps = walk.session
        if not _practice(ps, walk.spec):
            raise ProtocolConflict("this study has no practice round")
        if _step(ps, {**_pages(walk.spec), "practice": True}, set()) not in ("instructions", "practice"):
            raise ProtocolConflict("the practice round is over once training has started")
        try:
            check = practice_round.check_practice(
                ps.algorithm, _grid(ps), attempt.question, attempt.kind, attempt.preference, attempt.warning
            )
        except WireError as error:
            raise InvalidProtocolRequest(str(error)) from error
        number = stored_protocol.practice_attempts(walk.db, ps.id, attempt.question) + 1
        if number <= MAX_PRACTICE_ATTEMPTS:
            stored_protocol.add(
                walk.db,
                PracticeAnswer(
                    session_id=ps.id,
                    question=attempt.question,
                    attempt=number,
                    kind=attempt.kind,
                    # only the fields the question's kind takes (as the agent's answers are stored)
                    preference=None if attempt.kind == "hypothetical" else attempt.preference,
                    warning=attempt.warning if attempt.kind in ("justified_pair", "hypothetical") else None,
                    correct=check.correct,
                    response_ms=attempt.response_ms,
                ),
            )
        return {
            "question": attempt.question,
            "attempt": number,
            "correct": check.correct,
            "expected": check.expected,
            "unsafe": check.unsafe,
        }


def _pages(spec: ProtocolSpec) -> dict[str, bool]:
    return {page: spec.on(page) for page in ("consent", "instructions", "practice", "questionnaire", "debrief")}


# ---- questionnaire ----------------------------------------------------------------------------


def submit_questionnaire(factory: Factory, token: str, values: Mapping[str, Any]) -> dict[str, Any]:
    """Store the questionnaire's answers once the training is finished; the same answers again
    are a repeat (the same reply), different ones a conflict."""
    with _walk(factory, token, write=True) as walk:
        ps, spec = walk.session, walk.spec
        if not spec.on("questionnaire"):
            raise ProtocolConflict("this study has no questionnaire")
        answers = checked_answers(spec.items, values)
        if ps.questionnaire_at is not None:
            stored = [_item_answer(row) for row in stored_protocol.questionnaire_of(walk.db, ps.id)]
            if not same_answers(stored, answers):
                raise ProtocolConflict("the questionnaire was already submitted with other answers")
            return _state(walk)
        if ps.status != "finished":
            raise ProtocolConflict("the questionnaire comes after the training")
        now = utc_now()
        for answer in answers:
            walk.db.add(
                QuestionnaireAnswer(
                    session_id=ps.id,
                    item_id=answer.item_id,
                    item_type=answer.item_type,
                    value_number=answer.value_number,
                    value_text=answer.value_text,
                    answered_at=now,
                )
            )
        ps.questionnaire_at = now
        walk.db.flush()
        return _state(walk)


def _item_answer(row: QuestionnaireAnswer) -> ItemAnswer:
    return ItemAnswer(row.item_id, row.item_type, row.value_number, row.value_text)
