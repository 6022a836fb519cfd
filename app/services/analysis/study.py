"""What the analysis page of a study shows, from its participant sessions (excluded ones left out):
the finished sessions' final counters per algorithm, response times per question kind, where on
the grid questions were asked, and each session's training progress."""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sqlalchemy.orm import Session, sessionmaker

from app.core.gridworld import DEFAULT_MAP, GridMap
from app.db import sessions as stored_sessions
from app.db import study_analysis as db_study
from app.db.models import ParticipantSession, SessionEvent, Study
from app.errors import StudyNotFound
from app.services.simulation.runs import RUN_ALGORITHMS

Factory = sessionmaker[Session]
Series = dict[str, list[tuple[float, float]]]


@dataclass(frozen=True)
class StudyOverview:
    """The study and how many of its sessions are in the analysis."""

    study: Study
    sessions: int
    excluded: int
    finished: int


def overview(factory: Factory, study_id: int) -> StudyOverview:
    """The study (or ``StudyNotFound``) and its session counts."""
    with factory() as db:
        study = stored_sessions.study_by_id(db, study_id)
        if study is None:
            raise StudyNotFound(f"no study {study_id}")
        sessions = stored_sessions.sessions_of_study(db, study_id)
    excluded = sum(1 for s in sessions if s.excluded)
    finished = sum(1 for s in sessions if s.status == "finished" and not s.excluded)
    return StudyOverview(study=study, sessions=len(sessions), excluded=excluded, finished=finished)


def _sessions(factory: Factory, study_id: int) -> dict[int, ParticipantSession]:
    with factory() as db:
        return {s.id: s for s in stored_sessions.sessions_of_study(db, study_id) if not s.excluded}


def _events(factory: Factory, study_id: int, *event_types: str) -> Sequence[SessionEvent]:
    with factory() as db:
        return db_study.events_of_study(db, study_id, event_types)


def finished_groups(factory: Factory, study_id: int) -> tuple[dict[str, list[dict[str, int]]], dict[str, int]]:
    """Final counters (the "finished" event) of the sessions that found the optimal policy, per
    algorithm, and how many finished sessions per algorithm did not."""
    sessions = _sessions(factory, study_id)
    present = {s.algorithm for s in sessions.values()}
    order = [a for a in RUN_ALGORITHMS if a in present] + sorted(present - set(RUN_ALGORITHMS))
    optimal: dict[str, list[dict[str, int]]] = {a: [] for a in order}
    not_optimal = dict.fromkeys(order, 0)
    for event in _events(factory, study_id, "finished"):
        algorithm = sessions[event.session_id].algorithm
        if event.payload.get("optimal_found"):
            optimal[algorithm].append(
                {k: v for k, v in event.payload.items() if isinstance(v, int) and not isinstance(v, bool)}
            )
        else:
            not_optimal[algorithm] += 1
    return optimal, not_optimal


def response_times(factory: Factory, study_id: int) -> dict[str, list[float]]:
    """Accepted answers' response times (ms, measured in the browser) per question kind."""
    with factory() as db:
        answers = db_study.answers_of_study(db, study_id)
    times: dict[str, list[float]] = {}
    for answer in answers:
        times.setdefault(answer.kind, []).append(float(answer.response_ms))
    return times


def _study_grid(sessions: dict[int, ParticipantSession]) -> str:
    arts = Counter(s.map_art for s in sessions.values())
    return arts.most_common(1)[0][0] if arts else "\n".join(DEFAULT_MAP.art)


def query_counts(factory: Factory, study_id: int) -> tuple[np.ndarray, GridMap]:
    """How many questions were served at each cell (sessions on the study's most common map)."""
    sessions = _sessions(factory, study_id)
    art = _study_grid(sessions)
    grid = GridMap.from_ascii(art.split("\n"))
    counts = np.zeros(grid.shape, dtype=np.int64)
    for event in _events(factory, study_id, "query_served"):
        position = event.payload.get("position")
        if sessions[event.session_id].map_art != art or not isinstance(position, list) or len(position) != 2:
            continue
        row, col = position
        if isinstance(row, int) and isinstance(col, int) and 0 <= row < grid.shape[0] and 0 <= col < grid.shape[1]:
            counts[row, col] += 1
    return counts, grid


def _name(participant_session: ParticipantSession) -> str:
    label = f" {participant_session.label}" if participant_session.label else ""
    return f"#{participant_session.id} {participant_session.algorithm}{label}"


def greedy_returns(factory: Factory, study_id: int) -> Series:
    """Per session: the greedy policy's hidden return after each episode."""
    sessions = _sessions(factory, study_id)
    series: Series = {}
    for event in _events(factory, study_id, "greedy_check"):
        episode, value = event.payload.get("episode"), event.payload.get("hidden_return")
        if isinstance(episode, int) and isinstance(value, int | float):
            series.setdefault(_name(sessions[event.session_id]), []).append((float(episode), float(value)))
    return series


def questions_by_steps(factory: Factory, study_id: int) -> Series:
    """Per session: questions answered (episode gates left out) against steps executed."""
    sessions = _sessions(factory, study_id)
    series: Series = {}
    state: dict[int, tuple[int, int]] = {}  # session id -> (steps, questions)
    for event in _events(factory, study_id, "answer", "step"):
        steps, questions = state.get(event.session_id, (0, 0))
        if event.event_type == "step":
            steps += 1
        elif event.payload.get("kind") != "episode_gate":
            questions += 1
        state[event.session_id] = (steps, questions)
        series.setdefault(_name(sessions[event.session_id]), []).append((float(steps), float(questions)))
    return series
