"""Queries on studies and their sessions for the dashboard: listings, counts and the per-session
totals the live monitor derives from the event log. Callers own the transaction."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass

from sqlalchemy import case, func, select
from sqlalchemy.orm import Session

from app.db.locking import for_writer
from app.db.models import ParticipantSession, SessionAnswer, SessionEvent, Study


@dataclass(frozen=True)
class EventTotals:
    """What a session's event log says about its progress."""

    steps: int = 0
    deaths: int = 0
    episode: int = 0  # the highest episode a gate was served for (0: none yet)


def study_by_name(db: Session, name: str) -> Study | None:
    return db.scalar(select(Study).where(Study.name == name))


def lock_study(db: Session, study: Study) -> None:
    """Lock the study's row until the transaction ends (see ``app.db.locking``): link creation
    counts the study's sessions per algorithm and then adds to the smallest counts."""
    db.scalar(for_writer(select(Study).where(Study.id == study.id), lock=True))


def add_study(db: Session, study: Study) -> Study:
    db.add(study)
    db.flush()
    return study


def all_studies(db: Session) -> Sequence[Study]:
    """Every study, newest first."""
    return db.scalars(select(Study).order_by(Study.created_at.desc(), Study.id.desc())).all()


def status_counts(db: Session) -> dict[int, dict[str, int]]:
    """{study id: {session status: number of sessions}}."""
    rows = db.execute(
        select(ParticipantSession.study_id, ParticipantSession.status, func.count())
        .where(ParticipantSession.preview.is_(False))
        .group_by(ParticipantSession.study_id, ParticipantSession.status)
    ).all()
    counts: dict[int, dict[str, int]] = defaultdict(dict)
    for study_id, status, number in rows:
        counts[study_id][status] = number
    return dict(counts)


def algorithm_counts(db: Session, study_id: int) -> dict[str, int]:
    """{algorithm: number of the study's sessions that run it}."""
    rows = db.execute(
        select(ParticipantSession.algorithm, func.count())
        .where(ParticipantSession.study_id == study_id, ParticipantSession.preview.is_(False))
        .group_by(ParticipantSession.algorithm)
    ).all()
    return {algorithm: number for algorithm, number in rows}


def questions_answered(db: Session, study_id: int) -> dict[int, int]:
    """{session id: accepted answers that were not an episode gate}."""
    rows = db.execute(
        select(SessionAnswer.session_id, func.count())
        .join(ParticipantSession, ParticipantSession.id == SessionAnswer.session_id)
        .where(ParticipantSession.study_id == study_id, SessionAnswer.kind != "episode_gate")
        .group_by(SessionAnswer.session_id)
    ).all()
    return {session_id: number for session_id, number in rows}


def event_totals(db: Session, study_id: int) -> dict[int, EventTotals]:
    """{session id: totals} from the event log of the study's sessions, in one grouped query."""
    kind = SessionEvent.event_type
    drowned = SessionEvent.payload["drowned"].as_boolean()
    gate_episode = SessionEvent.payload["episode"].as_integer()
    rows = db.execute(
        select(
            SessionEvent.session_id,
            func.sum(case((kind == "step", 1), else_=0)),
            func.sum(case(((kind == "episode_end") & drowned.is_(True), 1), else_=0)),
            func.max(case((kind == "query_served", gate_episode), else_=None)),
        )
        .join(ParticipantSession, ParticipantSession.id == SessionEvent.session_id)
        .where(ParticipantSession.study_id == study_id, kind.in_(("step", "episode_end", "query_served")))
        .group_by(SessionEvent.session_id)
    ).all()
    return {
        session_id: EventTotals(steps=int(steps or 0), deaths=int(deaths or 0), episode=int(episode or 0))
        for session_id, steps, deaths, episode in rows
    }
