"""The human preferences as RLHF tooling reads them: JSON Lines, one record per accepted pair,
justified pair, extra preference or hypothetical answer (episode gates are not preferences).

Each record has the state (map, board and agent position), the move(s) asked about, the answer,
and ``memory``: the entries of the agent's preference memory X that this answer created or
changed, with mu (the target probability that ``first`` is preferred) as the agent stored it.
mu is read from the agent itself, replayed answer by answer exactly as the live session ran, so
it is what was trained on, not a re-derivation. See docs/data.md for the format and a reader.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any, TextIO

from sqlalchemy.orm import Session, sessionmaker

from app.core.agent import Agent
from app.core.memory import MemoryEntry
from app.db import answers_table as db_answers
from app.db import sessions as stored_sessions
from app.db.models import ParticipantSession, SessionAnswer
from app.services.data import export
from app.services.data.export import iso_utc
from app.services.participant import new_agent
from app.services.participant.wire import answer_from_wire, position_json, query_json

PREFERENCE_KINDS = ("pair", "justified_pair", "extra_preference", "hypothetical")
FORMAT_VERSION = 1
SESSIONS_PER_BATCH = 20

Factory = sessionmaker[Session]
Record = dict[str, Any]


def preference_records(factory: Factory, study_id: int | None = None) -> Iterator[Record]:
    """One record per accepted preference-type answer, in (session, question) order."""
    after = 0
    while True:
        with factory() as db:
            sessions = db_answers.session_batch(db, study_id, after, SESSIONS_PER_BATCH)
            answers = {s.id: list(stored_sessions.answers_of(db, s.id)) for s in sessions}
            refused = db_answers.refused_counts(db, [s.id for s in sessions]) if sessions else {}
            for participant_session in sessions:
                db.expunge(participant_session)
        for participant_session in sessions:
            refused_of = {index: n for (sid, index), n in refused.items() if sid == participant_session.id}
            yield from session_preference_records(participant_session, answers[participant_session.id], refused_of)
        if len(sessions) < SESSIONS_PER_BATCH:
            return
        after = sessions[-1].id


def session_preference_records(
    participant_session: ParticipantSession, rows: list[SessionAnswer], refused: Mapping[int, int] | None = None
) -> Iterator[Record]:
    """Replay the session's stored answers on a fresh agent; a record for each preference answer.
    ``refused``: the refused answers logged before each question's accepted one (by query index)."""
    agent = new_agent(participant_session)
    for row in rows:
        query = agent.pending
        if query is None:
            return  # answers past the end: the session is broken; the replay page says so
        before = _memory_snapshot(agent)
        body = query_json(query, row.query_index)
        agent.answer(answer_from_wire(query, row.kind, row.preference, row.warning))
        agent.drain_events()
        if row.kind in PREFERENCE_KINDS:
            record = _record(participant_session, agent, row, body, _changed(agent, before))
            record["refused_attempts"] = (refused or {}).get(row.query_index, 0)
            yield record


def _memory_snapshot(agent: Agent) -> dict[int, tuple[float, bool | None]]:
    return {id(entry): (entry.mu, entry.warning) for entry in agent.memory}


def _changed(agent: Agent, before: dict[int, tuple[float, bool | None]]) -> list[MemoryEntry]:
    return [entry for entry in agent.memory if before.get(id(entry)) != (entry.mu, entry.warning)]


def _record(
    participant_session: ParticipantSession,
    agent: Agent,
    row: SessionAnswer,
    body: dict[str, Any],
    changed: list[MemoryEntry],
) -> Record:
    position = tuple(body["position"])
    first = body.get("first", {}).get("action") if "first" in body else None
    second = body.get("second", {}).get("action") if "second" in body else None
    return {
        "format": FORMAT_VERSION,
        "session_id": participant_session.id,
        "study_id": participant_session.study_id,
        "algorithm": participant_session.algorithm,
        "query_index": row.query_index,
        "kind": row.kind,
        "state": {
            "map": participant_session.map_art.split("\n"),
            "board": agent.grid.render(position).split("\n"),
            "position": list(position),
        },
        "first": first,
        "second": second,
        "action": body.get("action", {}).get("action") if "action" in body else None,
        "origin": body.get("origin"),
        "after_the_fact": body.get("after_the_fact"),
        "preference": row.preference,
        "warning": row.warning,
        "agreed": row.agreed,
        "mu": _asked_mu(agent, position, first, second),
        "memory": [_entry_json(entry) for entry in changed],
        "response_ms": row.response_ms,
        "received_at": iso_utc(row.received_at),
    }


def _asked_mu(agent: Agent, position: tuple[int, ...], first: int | None, second: int | None) -> float | None:
    """mu of the memory entry about the asked pair after the answer, oriented so that it is
    p(first is preferred); None if the agent keeps no entry for it."""
    if first is None or second is None:
        return None
    entry = agent.memory.find((position[0], position[1]), first, second)
    if entry is None:
        return None
    return entry.mu if entry.first == first else 1.0 - entry.mu


def _entry_json(entry: MemoryEntry) -> Record:
    return {
        "position": position_json(entry.position),
        "first": int(entry.first),
        "second": int(entry.second),
        "mu": float(entry.mu),
        "warning": entry.warning,
    }


def write_jsonl(handle: TextIO, records: Iterator[Record]) -> int:
    """One JSON object per line; the number of lines."""
    count = 0
    for record in records:
        handle.write(json.dumps(record, sort_keys=True, ensure_ascii=False) + "\n")
        count += 1
    return count


def jsonl_chunks(records: Iterator[Record], per_chunk: int = 100) -> Iterator[str]:
    lines: list[str] = []
    for record in records:
        lines.append(json.dumps(record, sort_keys=True, ensure_ascii=False) + "\n")
        if len(lines) >= per_chunk:
            yield "".join(lines)
            lines = []
    yield "".join(lines)


def write_preferences_file(factory: Factory, path: Path, study_id: int | None = None) -> int:
    path.parent.mkdir(parents=True, exist_ok=True)
    with export.open_private(path, newline="\n") as handle:  # participant data: owner-only, as the CSVs
        return write_jsonl(handle, preference_records(factory, study_id))
