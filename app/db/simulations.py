"""SQL for stored simulation runs and their trials."""

from __future__ import annotations

from collections.abc import Collection, Sequence
from datetime import datetime

from sqlalchemy import func, or_, select, update
from sqlalchemy.orm import Session

from app.db.locking import for_writer
from app.db.models import SimulationRun, SimulationTrial, utc_now

UNFINISHED = ("queued", "running")


def add_run(db: Session, run: SimulationRun) -> SimulationRun:
    db.add(run)
    db.flush()
    return run


def run_by_id(db: Session, run_id: int, *, lock: bool = False) -> SimulationRun | None:
    """The run; ``lock=True`` for a writer that checks its status and then changes it (see
    ``app.db.locking``)."""
    return db.scalar(for_writer(select(SimulationRun).where(SimulationRun.id == run_id), lock))


def runs_by_ids(db: Session, run_ids: Collection[int]) -> Sequence[SimulationRun]:
    return db.scalars(select(SimulationRun).where(SimulationRun.id.in_(run_ids)).order_by(SimulationRun.id)).all()


def recent_runs(db: Session, limit: int = 200) -> Sequence[SimulationRun]:
    return db.scalars(select(SimulationRun).order_by(SimulationRun.id.desc()).limit(limit)).all()


def add_trials(db: Session, run_id: int, trials: Sequence[SimulationTrial]) -> None:
    """Store finished trials and count them in the run's progress."""
    db.add_all(trials)
    db.execute(
        update(SimulationRun)
        .where(SimulationRun.id == run_id)
        .values(trials_done=SimulationRun.trials_done + len(trials))
    )


def trials_of(db: Session, run_ids: Collection[int]) -> Sequence[SimulationTrial]:
    return db.scalars(
        select(SimulationTrial)
        .where(SimulationTrial.run_id.in_(run_ids))
        .order_by(SimulationTrial.run_id, SimulationTrial.trial_index)
    ).all()


def fail_orphaned_runs(db: Session, source: str, keep: Collection[int], error: str, stale_before: datetime) -> int:
    """Mark ``source``'s unfinished runs as failed, except ``keep`` and those whose process beat
    after ``stale_before``; returns how many."""
    statement = (
        update(SimulationRun)
        .where(
            SimulationRun.source == source,
            SimulationRun.status.in_(UNFINISHED),
            SimulationRun.id.not_in(keep),
            or_(SimulationRun.heartbeat_at.is_(None), SimulationRun.heartbeat_at <= stale_before),
        )
        .values(status="failed", error=error, finished_at=utc_now())
    )
    return int(db.execute(statement).rowcount or 0)  # type: ignore[attr-defined]


def beat(db: Session, run_ids: Collection[int], when: datetime) -> None:
    """The process running (or queueing) these runs is alive at ``when``."""
    db.execute(update(SimulationRun).where(SimulationRun.id.in_(run_ids)).values(heartbeat_at=when))


def live_unfinished_runs(db: Session, source: str, beat_after: datetime) -> int:
    """How many of ``source``'s runs are queued or running in a process that beat after ``beat_after``."""
    return int(
        db.scalar(
            select(func.count())
            .select_from(SimulationRun)
            .where(
                SimulationRun.source == source,
                SimulationRun.status.in_(UNFINISHED),
                SimulationRun.heartbeat_at > beat_after,
            )
        )
        or 0
    )
