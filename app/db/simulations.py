"""SQL for stored simulation runs and their trials."""

from __future__ import annotations

from collections.abc import Collection, Sequence

from sqlalchemy import select, update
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


def fail_orphaned_runs(db: Session, source: str, keep: Collection[int], error: str) -> int:
    """Mark ``source``'s unfinished runs, except ``keep``, as failed; returns how many."""
    statement = (
        update(SimulationRun)
        .where(SimulationRun.source == source, SimulationRun.status.in_(UNFINISHED), SimulationRun.id.not_in(keep))
        .values(status="failed", error=error, finished_at=utc_now())
    )
    return int(db.execute(statement).rowcount or 0)  # type: ignore[attr-defined]
