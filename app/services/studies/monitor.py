"""The live monitor of a study: one row per session, derived from the database only.

Progress comes from the stored event log (steps and episode ends are counted, the episode is the
latest episode gate served) and the accepted answers; no agent is replayed. The experimenter can
mark a session excluded (kept, but flagged for the analysis) or abandoned (it takes no more
answers).
"""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.db import sessions as stored_sessions
from app.db import studies as db_studies
from app.db.models import ParticipantSession, utc_now
from app.errors import Conflict
from app.services.data import quality
from app.services.operations import telemetry
from app.services.participant import SessionNotFound, idle
from app.services.participant.skips import diverged_at
from app.services.robot import channel as robot
from app.services.studies.catalogue import URL_PARAM_NAMES, StudyNotFound

IDLE_AFTER_SECONDS = 120
ABANDONABLE = ("created", "running")


class SessionFinished(Conflict):
    """A finished session cannot be abandoned."""


def snapshot(factory: sessionmaker[Session], study_id: int, now: datetime | None = None) -> dict[str, Any]:
    """The monitor's JSON: ``{"study_id", "generated_at", "counts", "sessions": [row, ...]}``."""
    now = now or utc_now()
    idle.expire_idle_of_study(factory, study_id)  # timed_out is a status: brought up to date on read
    with factory() as db:
        if stored_sessions.study_by_id(db, study_id) is None:
            raise StudyNotFound(f"no study has id {study_id}")
        sessions = stored_sessions.sessions_of_study(db, study_id)
        totals = db_studies.event_totals(db, study_id)
        answered = db_studies.questions_answered(db, study_id)
        rows = [_row(s, totals.get(s.id, db_studies.EventTotals()), answered.get(s.id, 0), now) for s in sessions]
        with_robot = robot.sessions_with_robot(db, [s.id for s in sessions])
        for row, participant_session in zip(rows, sessions, strict=True):
            state = robot.robot_state(db, participant_session, now) if participant_session.id in with_robot else None
            row["robot"] = state.status if state else robot.NO_ROBOT.status  # late/offline are flagged
    flags = quality.study_flags(factory, study_id, sum(s.events_count for s in sessions))
    for row in rows:
        row["quality_flag"] = flags.get(row["id"])  # why the answers look careless (None: they do not)
    counts: dict[str, int] = {}
    for row in rows:
        counts[row["status"]] = counts.get(row["status"], 0) + 1
    counts["excluded"] = sum(1 for row in rows if row["excluded"])
    counts["idle"] = sum(1 for row in rows if row["idle"])
    counts["robot_stuck"] = sum(1 for row in rows if row["robot"] in robot.STUCK)
    counts["diverged"] = sum(1 for row in rows if row["replay_diverged_at"] is not None)
    return {"study_id": study_id, "generated_at": now.isoformat(), "counts": counts, "sessions": rows}


def participant_label(participant_session: ParticipantSession) -> str:
    """How the monitor names a session: its recruitment id if any, else its label, else its id."""
    if participant_session.platform_id:
        return f"{participant_session.platform_id} ({participant_session.platform})"
    params = participant_session.url_params or {}
    for name in URL_PARAM_NAMES:
        if params.get(name):
            return params[name]
    return participant_session.label or f"session {participant_session.id}"


def _row(
    participant_session: ParticipantSession, totals: db_studies.EventTotals, answered: int, now: datetime
) -> dict[str, Any]:
    started = _aware(participant_session.started_at)
    last = _aware(participant_session.last_activity_at)
    idle_seconds = None if last is None else max(0, int((now - last).total_seconds()))
    active_seconds = None if started is None or last is None else max(0, int((last - started).total_seconds()))
    return {
        "id": participant_session.id,
        "participant": participant_label(participant_session),
        "algorithm": participant_session.algorithm,
        "status": participant_session.status,
        "episode": totals.episode,
        "steps": totals.steps,
        "questions_answered": answered,
        "deaths": totals.deaths,
        "misses": participant_session.misses,
        "started_at": started.isoformat() if started else None,
        "last_activity_at": last.isoformat() if last else None,
        "active_seconds": active_seconds,
        "idle_seconds": idle_seconds,
        "idle": participant_session.status == "running"
        and idle_seconds is not None
        and idle_seconds > IDLE_AFTER_SECONDS,
        "excluded": participant_session.excluded,
        "platform": participant_session.platform,
        "platform_id": participant_session.platform_id,
        # The first stored answer a rebuild on another machine could not replay (None: all replay).
        "replay_diverged_at": diverged_at(participant_session),
    }


def _aware(moment: datetime | None) -> datetime | None:
    """SQLite gives back naive datetimes; they are UTC."""
    if moment is None or moment.tzinfo is not None:
        return moment
    return moment.replace(tzinfo=UTC)


def set_excluded(factory: sessionmaker[Session], session_id: int, excluded: bool = True) -> dict[str, Any]:
    """Mark the session excluded from (or back in) the analysis; returns its id, status, flag."""
    with factory() as db, db.begin():
        participant_session = _session(db, session_id)
        participant_session.excluded = excluded
        return _brief(participant_session)


def abandon(factory: sessionmaker[Session], session_id: int) -> dict[str, Any]:
    """Close a created or running session: it takes no more answers. A finished one is a 409."""
    with factory() as db, db.begin():
        participant_session = _session(db, session_id)
        if participant_session.status == "finished":
            raise SessionFinished(f"session {session_id} is finished; it cannot be abandoned")
        if participant_session.status in ABANDONABLE:
            participant_session.status = "abandoned"
            telemetry.session_abandoned(session_id)  # logged before the commit: it may yet fail
        return _brief(participant_session)


def _session(db: Session, session_id: int) -> ParticipantSession:
    # Locked: an answer being stored by another server process must not finish the session
    # between our status check and our write.
    participant_session = stored_sessions.session_for_update(db, session_id)
    if participant_session is None:
        raise SessionNotFound(f"no session has id {session_id}")
    return participant_session


def _brief(participant_session: ParticipantSession) -> dict[str, Any]:
    return {
        "id": participant_session.id,
        "study_id": participant_session.study_id,
        "status": participant_session.status,
        "excluded": participant_session.excluded,
    }
