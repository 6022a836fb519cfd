"""Replay of a participant session from its stored log alone: a timeline of frames and, for any
frame, the agent's policy at that point.

A frame is one event of the session's log (query served, answer, refused answer, executed step,
episode end, greedy check, finished) with the agent's position and the number of accepted answers
so far. The policy after N answers is recomputed by feeding a fresh agent (same seed and
configuration) the first N stored answers; a ``PolicyReplayer`` keeps one such agent per recently
viewed session and only moves it forward, caching the policy at every answer count it passes, so
stepping or playing through a session costs one replay in total (going back before the cached
agent is served from that cache).
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.core.agent import Agent
from app.core.gridworld import ACTIONS, FREE, GOAL, WALL, WATER, Action, GridMap, Position
from app.db import exports
from app.db import sessions as stored_sessions
from app.db.models import ParticipantSession, SessionAnswer, SessionEvent
from app.errors import Invalid
from app.services.data.export import iso_utc
from app.services.participant import SessionNotFound, grid_of, new_agent
from app.services.participant.skips import diverged_at
from app.services.participant.wire import WireError, answer_from_wire, grid_json, query_digest

MAX_CACHED_SESSIONS = 4
ARROWS = {Action.UP: "^", Action.DOWN: "v", Action.LEFT: "<", Action.RIGHT: ">"}
TERRAIN_CHARS = {WALL: "#", WATER: "W", GOAL: "G", FREE: "."}

Factory = sessionmaker[Session]
PolicyCells = list[dict[str, Any]]


class AnswerCountOutOfRange(Invalid):
    """A policy asked for after more answers than the session has (or fewer than none)."""


class ReplayOffRecord(Invalid):
    """The re-computation left the record (another machine signature) so far that a stored
    answer no longer fits the question it asks: the policy past it cannot be recomputed here."""


# ---- timeline ---------------------------------------------------------------------------------


def load_session(factory: Factory, session_id: int) -> ParticipantSession:
    """The session row (detached); ``SessionNotFound`` if there is none."""
    with factory() as db:
        participant_session = stored_sessions.session_by_id(db, session_id)
        if participant_session is None:
            raise SessionNotFound(f"no session has id {session_id}")
        db.expunge(participant_session)
    return participant_session


def summary_of(factory: Factory, session_id: int) -> dict[str, Any]:
    """The session as the replay page heads it; ``SessionNotFound`` if there is none."""
    with factory() as db:
        participant_session = stored_sessions.session_by_id(db, session_id)
        if participant_session is None:
            raise SessionNotFound(f"no session has id {session_id}")
        return session_summary(participant_session, exports.study_name(db, participant_session.study_id) or "")


def timeline(factory: Factory, session_id: int) -> dict[str, Any]:
    """The session, its map and one frame per logged event, in order."""
    with factory() as db:
        participant_session = stored_sessions.session_by_id(db, session_id)
        if participant_session is None:
            raise SessionNotFound(f"no session has id {session_id}")
        study = exports.study_name(db, participant_session.study_id)
        events = stored_sessions.events_of(db, session_id)
        summary = session_summary(participant_session, study or "")
        grid = grid_of(participant_session)
        frames = frames_of(events, grid)
    return {"session": summary, "grid": grid_json(grid), "frames": frames}


def session_summary(participant_session: ParticipantSession, study: str) -> dict[str, Any]:
    ps = participant_session
    return {
        "id": ps.id,
        "study_id": ps.study_id,
        "study": study,
        "label": ps.label,
        "algorithm": ps.algorithm,
        "setting": ps.setting,
        "seed": ps.seed,
        "answer_check": ps.answer_check,
        "status": ps.status,
        "excluded": ps.excluded,
        "answers_count": ps.answers_count,
        "misses": ps.misses,
        "machine": ps.machine,
        "replay_diverged_at": diverged_at(ps),
        "replay_skips": ps.replay_skips or [],
        "created_at": iso_utc(ps.created_at),
        "finished_at": iso_utc(ps.finished_at) if ps.finished_at else None,
    }


@dataclass
class _Cursor:
    """What the agent looks like between events while walking the log."""

    agent: Position
    answers: int = 0
    episode: int = 0
    query: dict[str, Any] | None = None
    extra: dict[str, Any] = field(default_factory=dict)


def frames_of(events: Sequence[SessionEvent], grid: GridMap) -> list[dict[str, Any]]:
    """One frame per event: what happened, the agent's position and the answers so far."""
    cursor = _Cursor(agent=grid.start)
    frames = []
    for index, event in enumerate(events):
        detail = {k: v for k, v in event.payload.items() if k != "board"}
        _advance(cursor, event.event_type, event.query_index, detail, grid)
        frames.append(
            {
                "index": index,
                "seq": event.seq,
                "type": event.event_type,
                "time": iso_utc(event.created_at),
                "query_index": event.query_index,
                "answers": cursor.answers,
                "episode": cursor.episode,
                "agent": list(cursor.agent),
                "death": bool(detail.get("drowned")) and event.event_type == "step",
                "query": cursor.query if event.event_type in ("query_served", "answer", "answer_refused") else None,
                "detail": detail,
                "text": describe(event.event_type, event.query_index, detail),
            }
        )
    return frames


def _advance(cursor: _Cursor, event_type: str, query_index: int | None, detail: dict[str, Any], grid: GridMap) -> None:
    if event_type == "query_served":
        cursor.query = detail
        if detail.get("kind") == "episode_gate":
            cursor.agent = grid.start
            cursor.episode = int(detail.get("episode", cursor.episode + 1))
    elif event_type == "answer" and query_index is not None:
        cursor.answers = query_index + 1
    elif event_type == "step":
        cursor.agent = (int(detail["to"][0]), int(detail["to"][1]))


def _word(move: object) -> str:
    if isinstance(move, dict):
        move = move.get("action")
    return Action(int(move)).word if isinstance(move, int) else "?"


def _at(detail: dict[str, Any]) -> str:
    position = detail.get("position") or ["?", "?"]
    return f"({position[0]},{position[1]})"


def _number(value: object) -> str:
    return f"{value:g}" if isinstance(value, int | float) else str(value)


def _describe_query(detail: dict[str, Any]) -> str:
    kind = detail.get("kind")
    if kind == "episode_gate":
        return f"start episode {detail.get('episode')}?"
    late = " [after the fact]" if detail.get("after_the_fact") else ""
    origin = f" [{detail['origin']}]" if detail.get("origin") else ""
    if kind == "hypothetical":
        return f"hypothetical: would {_word(detail.get('action'))} at {_at(detail)} be dangerous?{origin}{late}"
    pair = f"{_word(detail.get('first'))} or {_word(detail.get('second'))} at {_at(detail)}?"
    if kind == "extra_preference":
        return f"extra preference: {pair}{origin}{late}"
    return f"{kind}: {pair}{late}"


def _describe_answer(detail: dict[str, Any]) -> str:
    parts = [str(detail.get("kind"))]
    if detail.get("preference") is not None:
        parts.append(str(detail["preference"]))
    if detail.get("warning") is not None:
        parts.append("warning" if detail["warning"] else "no warning")
    agreement = "agrees" if detail.get("agreed") else "disagrees"
    return f"{' '.join(parts)}, {detail.get('response_ms')} ms, {agreement} with the simulated human"


def _describe_step(detail: dict[str, Any]) -> str:
    start, end = detail.get("from") or ["?", "?"], detail.get("to") or ["?", "?"]
    outcome = " (DROWNED)" if detail.get("drowned") else (" (goal)" if detail.get("goal") else "")
    return (
        f"episode {detail.get('episode')} step {detail.get('step')}: ({start[0]},{start[1]}) "
        f"{_word(detail.get('action'))} -> ({end[0]},{end[1]}){outcome}"
    )


def describe(event_type: str, query_index: int | None, detail: dict[str, Any]) -> str:
    """One line saying what the event was."""
    if event_type == "query_served":
        return f"Q{query_index} asked: {_describe_query(detail)}"
    if event_type == "answer":
        return f"Q{query_index} answered: {_describe_answer(detail)}"
    if event_type == "answer_refused":
        return f"Q{query_index} answer refused (miss): {_describe_answer(detail)}"
    if event_type == "step":
        return _describe_step(detail)
    if event_type == "episode_end":
        how = "drowned" if detail.get("drowned") else "ended"
        steps, hidden = detail.get("steps"), _number(detail.get("hidden_return"))
        return f"episode {detail.get('episode')} {how} after {steps} steps, hidden return {hidden}"
    if event_type == "greedy_check":
        verdict = "optimal" if detail.get("optimal") else "not optimal"
        hidden = _number(detail.get("hidden_return"))
        return f"greedy check after episode {detail.get('episode')}: return {hidden}, {verdict}"
    if event_type == "divergence":
        stop = detail.get("stored_count")
        return (
            f"Q{query_index}: a rebuild on {detail.get('replay_machine')} asked another question than the one"
            f" answered (recorded on {detail.get('session_machine')}); answers {query_index} to {_number(stop)}"
            " (excluded) kept, not replayed; the session went on from the answers before"
        )
    if event_type == "finished":
        found = "optimal policy found" if detail.get("optimal_found") else "no optimal policy"
        return f"finished: {detail.get('episodes')} episodes, {detail.get('deaths')} deaths, {found}"
    return event_type


# ---- policies ---------------------------------------------------------------------------------


def policy_cells(agent: Agent) -> PolicyCells:
    """The probability of each move in every free cell, and the most likely move."""
    cells = []
    for position in agent.grid.free_positions():
        probabilities = [float(p) for p in agent.policy.probabilities(position).tolist()]
        best = max(range(len(ACTIONS)), key=probabilities.__getitem__)
        cells.append({"position": [position[0], position[1]], "probabilities": probabilities, "best": best})
    return cells


@dataclass
class _Replay:
    """One session's replayed agent, its stored answers and the policies seen so far."""

    participant_session: ParticipantSession
    rows: list[SessionAnswer]
    agent: Agent
    policies: dict[int, PolicyCells] = field(default_factory=dict)
    # The first stored answer whose question this re-computation does not reproduce (its digest
    # differs), and the first one a rebuild could not replay (recorded on the session).
    left_record_at: int | None = None
    recorded_divergence: int | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)


class PolicyReplayer:
    """The policy of a session's agent after its first N stored answers, recomputed from the log."""

    def __init__(self, factory: Factory, max_sessions: int = MAX_CACHED_SESSIONS) -> None:
        self._factory = factory
        self._max_sessions = max_sessions
        self._replays: OrderedDict[int, _Replay] = OrderedDict()
        self._guard = threading.Lock()
        self.rebuilds = 0  # fresh agents made (for tests and benchmarks)

    def policy(self, session_id: int, answers: int | None = None) -> dict[str, Any]:
        """{"answers", "answers_total", "cells", "left_record_at", "recomputed"} after ``answers``
        answers (default: all). ``left_record_at`` is the first answer from which this replay is
        a re-computation that left the record (its question is not the one stored, or the session
        records a divergence there; None: it reproduces the record as far as it went), and
        ``recomputed`` says whether this policy lies past it."""
        replay = self._replay_for(session_id)
        with replay.lock:
            total = self._refresh(replay, answers)
            wanted = total if answers is None else answers
            if not 0 <= wanted <= total:
                raise AnswerCountOutOfRange(f"answers must be between 0 and {total} for session {session_id}")
            cells = replay.policies.get(wanted)
            if cells is None:
                cells = self._advance(replay, wanted)
            left = min((i for i in (replay.left_record_at, replay.recorded_divergence) if i is not None), default=None)
        return {
            "session_id": session_id,
            "answers": wanted,
            "answers_total": total,
            "cells": cells,
            "left_record_at": left,
            "recomputed": left is not None and wanted >= left,
        }

    def _replay_for(self, session_id: int) -> _Replay:
        with self._guard:
            replay = self._replays.get(session_id)
            if replay is not None:
                self._replays.move_to_end(session_id)
                return replay
        participant_session = load_session(self._factory, session_id)
        replay = _Replay(participant_session, [], self._fresh_agent(participant_session))
        with self._guard:
            replay = self._replays.setdefault(session_id, replay)
            while len(self._replays) > self._max_sessions:
                self._replays.popitem(last=False)
        return replay

    def _fresh_agent(self, participant_session: ParticipantSession) -> Agent:
        self.rebuilds += 1
        return new_agent(participant_session)

    def _refresh(self, replay: _Replay, wanted: int | None) -> int:
        """Reload the stored answers if the request may need more than are known; return their count."""
        if wanted is None or wanted > len(replay.rows) or not replay.rows:
            with self._factory() as db:
                stored = stored_sessions.session_by_id(db, replay.participant_session.id)
                replay.recorded_divergence = None if stored is None else diverged_at(stored)
                replay.rows = list(stored_sessions.answers_of(db, replay.participant_session.id))
                for row in replay.rows:
                    db.expunge(row)
        return len(replay.rows)

    def _advance(self, replay: _Replay, wanted: int) -> PolicyCells:
        """Move the agent to ``wanted`` answers (a fresh one if it is past them), caching every
        policy on the way; return the policy at ``wanted``."""
        agent = replay.agent
        if agent.answers_received > wanted:
            agent = replay.agent = self._fresh_agent(replay.participant_session)
        replay.policies.setdefault(agent.answers_received, policy_cells(agent))
        for row in replay.rows[agent.answers_received : wanted]:
            pending = agent.pending
            off_record = row.query_digest is not None and (pending is None or query_digest(pending) != row.query_digest)
            if off_record and replay.left_record_at is None:
                replay.left_record_at = row.query_index
            if pending is None:
                raise ReplayOffRecord(
                    f"the re-computation of session {replay.participant_session.id} ends before its answer"
                    f" {row.query_index}: the policy past it cannot be recomputed on this machine"
                )
            try:
                answer = answer_from_wire(pending, row.kind, row.preference, row.warning)
            except WireError as error:
                raise ReplayOffRecord(
                    f"stored answer {row.query_index} of session {replay.participant_session.id} does not fit the"
                    f" question the re-computation asks ({error}): the policy past it cannot be recomputed here"
                ) from error
            agent.answer(answer)
            agent.drain_events()
            replay.policies.setdefault(agent.answers_received, policy_cells(agent))
        return replay.policies[wanted]


# ---- terminal rendering -----------------------------------------------------------------------


def timeline_lines(frames: Sequence[dict[str, Any]]) -> list[str]:
    """One line per frame: seq, time and what happened."""
    return [f"{frame['seq']:>5}  {frame['time']}  {frame['text']}" for frame in frames]


def policy_ascii(grid: GridMap, cells: PolicyCells) -> str:
    """The map with the most likely move drawn in every free cell (^ v < >)."""
    best = {(cell["position"][0], cell["position"][1]): cell["best"] for cell in cells}
    rows = []
    for r in range(grid.shape[0]):
        chars = []
        for c in range(grid.shape[1]):
            move = best.get((r, c))
            chars.append(ARROWS[Action(move)] if move is not None else TERRAIN_CHARS.get(grid.cell((r, c)), "?"))
        rows.append("".join(chars))
    return "\n".join(rows)
