"""answers.csv: one row per question served to a participant, with its accepted answer, the
refused attempts before it, both clocks' response times and the simulated human's answer.

This is the shape trial-level analyses take (one row per trial, as jsPsych or oTree export): no
join of ``query_served`` and ``answer`` events by hand. Rows are built session by session from the
stored log, a batch of sessions per short transaction, so a download streams.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.core.gridworld import GridMap
from app.core.oracle import SimulatedHuman, simulated_human_for
from app.db import answers_table as db_answers
from app.db.models import ParticipantSession, SessionEvent
from app.services.data.columns import Column
from app.services.participant.skips import is_skipped
from app.services.participant.wire import QUERY_KINDS, answer_to_wire, query_from_json

SESSIONS_PER_BATCH = 50
PHASES = ("practice", "training")
ALGORITHMS = ("parenting", "jpal", "jpal-ha")
ORIGINS = ("btfq", "atfq", "deadly_pattern")
PREFERENCES = ("first", "second", "either", "neither", "none")
PREFERENCE_KINDS = ("pair", "justified_pair", "extra_preference")
WARNING_KINDS = ("justified_pair", "hypothetical")
# Query parameters of a participant link that name the participant (recruitment platforms).
PARTICIPANT_PARAMETERS = ("PROLIFIC_PID", "workerId", "participant", "participant_id")

Factory = sessionmaker[Session]
Record = dict[str, Any]

ANSWER_COLUMNS: tuple[Column, ...] = (
    Column("session_id", "integer", "Participant session id (sessions.csv)."),
    Column("study_id", "integer", "Study id."),
    Column(
        "participant",
        "string",
        "The participant's platform id from the link (" + ", ".join(PARTICIPANT_PARAMETERS) + "; empty if none).",
    ),
    Column("label", "string", "Label given to the session when it was created."),
    Column("algorithm", "string", "The session's algorithm.", values=ALGORITHMS),
    Column("setting", "string", "Query probability preset.", values=("conservative", "relaxed")),
    Column("answer_check", "string", "retry (disagreeing answers are refused) or accept.", values=("retry", "accept")),
    Column("excluded", "boolean", "The session is excluded from analysis by the experimenter."),
    Column(
        "phase",
        "string",
        "training: a question of the agent's training (every row today); practice: a scripted practice "
        "question, never training data.",
        values=PHASES,
    ),
    Column("query_index", "integer", "0-based number of the question in the session (events.csv query_index)."),
    Column("kind", "string", "Question kind.", values=tuple(QUERY_KINDS.values())),
    Column("is_question", "boolean", "false for an episode_gate (the 'ready for the next episode' screen)."),
    Column("episode", "integer", "Training episode the question was asked in (1-based, as the episode gates)."),
    Column("step", "integer", "Moves already executed in that episode when the question was served."),
    Column("position_row", "integer", "Row of the state the question is about."),
    Column("position_col", "integer", "Column of the state the question is about."),
    Column(
        "board",
        "string",
        "The board as the participant saw it, ASCII rows joined with '/' (without the agent A where board_hidden).",
    ),
    Column(
        "board_hidden",
        "boolean",
        "The page hid the agent on the board: the robot on the floor showed the position (study options "
        "robot_wait and robot_shows_position, a robot key, a question about the current state).",
    ),
    Column("first", "integer", "First proposed move (pair, justified_pair, extra_preference)."),
    Column("second", "integer", "Second proposed move (pair, justified_pair, extra_preference)."),
    Column("action", "integer", "The move asked about (hypothetical)."),
    Column("origin", "string", "What led to a hypothetical or extra question.", values=ORIGINS),
    Column("after_the_fact", "boolean", "The question is about a recorded earlier state."),
    Column("served_at", "datetime", "When the question was served (server clock)."),
    Column(
        "answered",
        "boolean",
        "An answer was accepted (false: the session stopped at this question, or a rebuild on another machine"
        " asked another question in its place: the row after it, of the same query_index).",
    ),
    Column(
        "replayed",
        "boolean",
        "The accepted answer is part of the agent's training as rebuilt today: false for the answers a rebuild on"
        " another machine could not replay (sessions.csv replay_skips); they are kept, not used.",
    ),
    Column("preference", "string", "The accepted answer's preference.", values=PREFERENCES),
    Column("warning", "boolean", "The accepted answer's warning (justified_pair, hypothetical)."),
    Column("agreed", "boolean", "The accepted answer agrees with the simulated human."),
    Column("refused_attempts", "integer", "Answers refused (retry mode) before the accepted one."),
    Column("attempts", "integer", "Answers sent to this question: refused ones plus the accepted one."),
    Column("first_attempt_agreed", "boolean", "The first answer sent agreed with the simulated human."),
    Column("response_ms", "integer", "Browser clock: first paint of the question to the accepted answer.", unit="ms"),
    Column("preference_ms", "integer", "Browser clock: time to the preference part (justified_pair).", unit="ms"),
    Column("total_response_ms", "integer", "Browser clock: sum of response_ms over every attempt.", unit="ms"),
    Column("received_at", "datetime", "When the server received the accepted answer."),
    Column("server_ms", "integer", "Server clock: served_at to received_at of the accepted answer.", unit="ms"),
    Column("human_preference", "string", "The simulated human's preference for this question.", values=PREFERENCES),
    Column("human_warning", "boolean", "The simulated human's warning for this question."),
    Column(
        "simulated",
        "boolean",
        "An answer to this question came from a simulated participant (`jpal bot`), not a person.",
    ),
)


@dataclass
class _Episode:
    """Where a session's log is: the current episode and the moves made in it."""

    number: int = 1
    steps: int = 0

    def follow(self, event: SessionEvent) -> None:
        payload = event.payload
        if event.event_type == "step":
            self.number, self.steps = int(payload.get("episode", self.number)), self.steps + 1  # type: ignore[call-overload]
        elif event.event_type == "episode_end":
            self.number, self.steps = self.number + 1, 0


@dataclass
class _Question:
    row: Record
    attempts: list[dict[str, Any]] = field(default_factory=list)


def answer_records(factory: Factory, study_id: int | None = None) -> Iterator[Record]:
    """One record per served question (of ``study_id``, or of all studies), in (session, query) order."""
    after = 0
    while True:
        with factory() as db:
            sessions = db_answers.session_batch(db, study_id, after, SESSIONS_PER_BATCH)
            ids = [s.id for s in sessions]
            events = db_answers.question_events(db, ids) if sessions else []
            hidden_since = db_answers.board_hidden_since(db, ids) if sessions else {}
            records = list(_records(sessions, events, hidden_since))
        yield from records
        if len(sessions) < SESSIONS_PER_BATCH:
            return
        after = sessions[-1].id


def _records(
    sessions: Sequence[ParticipantSession], events: Sequence[SessionEvent], hidden_since: Mapping[int, datetime]
) -> Iterator[Record]:
    by_session: dict[int, list[SessionEvent]] = {s.id: [] for s in sessions}
    for event in events:
        by_session[event.session_id].append(event)
    for participant_session in sessions:
        events_of = by_session[participant_session.id]
        yield from session_answer_records(participant_session, events_of, hidden_since.get(participant_session.id))


def session_answer_records(
    participant_session: ParticipantSession, events: Sequence[SessionEvent], board_hidden_since: datetime | None = None
) -> Iterator[Record]:
    """The rows of one session from its log events (in seq order). ``board_hidden_since``: when
    the page started hiding the agent (app.services.robot.channel.with_robot), None if it never did."""
    base = _session_columns(participant_session)
    human = simulated_human_for(GridMap.from_ascii(participant_session.map_art.split("\n")))
    where = _Episode()
    question: _Question | None = None
    for event in events:
        if event.event_type == "query_served":
            if question is not None:
                yield _finish(question)
            question = _Question(_served_row(base, event, where, human))
            question.row["replayed"] = not is_skipped(participant_session, event.query_index)
            _hide_agent_if_hidden(question.row, board_hidden_since)
        elif event.event_type in ("answer", "answer_refused") and question is not None:
            question.attempts.append({"accepted": event.event_type == "answer", **event.payload})
        else:
            where.follow(event)
    if question is not None:
        yield _finish(question)


def _session_columns(participant_session: ParticipantSession) -> Record:
    params = participant_session.url_params or {}
    participant = next((params[name] for name in PARTICIPANT_PARAMETERS if params.get(name)), None)
    return {
        "session_id": participant_session.id,
        "study_id": participant_session.study_id,
        "participant": participant,
        "label": participant_session.label,
        "algorithm": participant_session.algorithm,
        "setting": participant_session.setting,
        "answer_check": participant_session.answer_check,
        "excluded": participant_session.excluded,
        "phase": "training",
    }


def _served_row(base: Record, event: SessionEvent, where: _Episode, human: SimulatedHuman) -> Record:
    payload = event.payload
    kind = payload["kind"]
    row: Record = {**base, "query_index": event.query_index, "kind": kind, "is_question": kind != "episode_gate"}
    row["served_at"] = _time(payload.get("served_at"))
    if kind == "episode_gate":
        row.update(episode=payload.get("episode"), step=0)
        return row
    row.update(episode=where.number, step=where.steps)
    position = payload.get("position")
    if isinstance(position, list) and len(position) == 2:
        row["position_row"], row["position_col"] = position
    board = payload.get("board")
    if isinstance(board, list):
        row["board"] = "/".join(str(line) for line in board)
    for key in ("first", "second", "action"):
        move = payload.get(key)
        row[key] = move.get("action") if isinstance(move, dict) else None
    row["origin"] = payload.get("origin")
    row["after_the_fact"] = payload.get("after_the_fact")
    row["human_preference"], row["human_warning"] = answer_to_wire(human.answer(query_from_json(dict(payload))))
    return row


def _hide_agent_if_hidden(row: Record, hidden_since: datetime | None) -> None:
    """Mark (and show as shown) a board the page hid the agent on: as ``with_robot`` decides, a
    question about the current state, served once the session had its robot key."""
    served = row.get("served_at")
    if served is not None and served.tzinfo is None:
        served = served.replace(tzinfo=UTC)
    about_now = row["is_question"] and not row.get("after_the_fact")
    hidden = hidden_since is not None and about_now and served is not None and served >= hidden_since
    row["board_hidden"] = hidden
    if hidden and isinstance(row.get("board"), str):
        row["board"] = row["board"].replace("A", ".")  # the agent stands on free road; the page drew that


def _finish(question: _Question) -> Record:
    row, attempts = question.row, question.attempts
    accepted = next((a for a in attempts if a["accepted"]), None)
    row["refused_attempts"] = sum(1 for a in attempts if not a["accepted"])
    row["attempts"] = len(attempts)
    row["first_attempt_agreed"] = attempts[0].get("agreed") if attempts else None
    row["total_response_ms"] = sum(int(a.get("response_ms") or 0) for a in attempts) if attempts else None
    row["answered"] = accepted is not None
    row["simulated"] = any(a.get("simulated") for a in attempts)
    if accepted is not None:
        row.update({key: accepted.get(key) for key in ("agreed", "response_ms", "preference_ms")})
        kind = row["kind"]  # as stored in session_answers: only the parts this kind of question has
        row["preference"] = accepted.get("preference") if kind in PREFERENCE_KINDS else None
        row["warning"] = accepted.get("warning") if kind in WARNING_KINDS else None
        row["received_at"] = _time(accepted.get("received_at"))
        row["server_ms"] = _milliseconds(row["served_at"], row["received_at"])
    return row


def _time(text: object) -> datetime | None:
    return datetime.fromisoformat(text) if isinstance(text, str) else None


def _milliseconds(start: datetime | None, end: datetime | None) -> int | None:
    if start is None or end is None:
        return None
    return round((end - start).total_seconds() * 1000)


def answers_by_session(records: Sequence[Mapping[str, Any]]) -> dict[int, list[Mapping[str, Any]]]:
    """The rows of each session, in query order."""
    grouped: dict[int, list[Mapping[str, Any]]] = {}
    for record in records:
        grouped.setdefault(record["session_id"], []).append(record)
    return grouped
