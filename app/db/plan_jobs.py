"""SQL for the plans started from the dashboard (``app.services.planning.jobs``)."""

from __future__ import annotations

from collections.abc import Sequence
from datetime import datetime
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from app.db.models import PlanJob, Study, utc_now


def add_job(db: Session, job: PlanJob) -> PlanJob:
    db.add(job)
    db.flush()
    return job


def job_by_id(db: Session, job_id: int) -> PlanJob | None:
    return db.get(PlanJob, job_id)


def jobs_of(db: Session, experimenter_id: int, limit: int = 20) -> Sequence[PlanJob]:
    """The account's most recent plans, newest first."""
    return db.scalars(
        select(PlanJob).where(PlanJob.experimenter_id == experimenter_id).order_by(PlanJob.id.desc()).limit(limit)
    ).all()


def live_running_jobs(db: Session, beat_after: datetime) -> int:
    """How many plans are running in a process that beat after ``beat_after`` (every process's)."""
    return int(
        db.scalar(
            select(func.count())
            .select_from(PlanJob)
            .where(PlanJob.status == "running", PlanJob.heartbeat_at > beat_after)
        )
        or 0
    )


def set_progress(db: Session, job_id: int, stage: str, done: int, total: int, when: datetime) -> bool:
    """The job's stage and count; also its heartbeat. False: the job is no longer running (it
    was stopped, or failed as stale)."""
    statement = (
        update(PlanJob)
        .where(PlanJob.id == job_id, PlanJob.status == "running")
        .values(stage=stage[:64], done=done, total=total, heartbeat_at=when)
    )
    return bool(db.execute(statement).rowcount)  # type: ignore[attr-defined]


def beat(db: Session, job_id: int, when: datetime) -> bool:
    """The job's process is alive at ``when``; False: the job is no longer running."""
    statement = update(PlanJob).where(PlanJob.id == job_id, PlanJob.status == "running").values(heartbeat_at=when)
    return bool(db.execute(statement).rowcount)  # type: ignore[attr-defined]


def stop(db: Session, job_id: int, error: str) -> bool:
    """Mark a running job failed with ``error`` (its process sees it at its next write)."""
    statement = (
        update(PlanJob)
        .where(PlanJob.id == job_id, PlanJob.status == "running")
        .values(status="failed", error=error, finished_at=utc_now())
    )
    return bool(db.execute(statement).rowcount)  # type: ignore[attr-defined]


def finish(
    db: Session,
    job_id: int,
    status: str,
    seconds: float,
    result: dict[str, Any] | None = None,
    plot_png: bytes | None = None,
    error: str | None = None,
) -> None:
    """End a running job (one stopped or failed as stale meanwhile keeps its state; its time is set)."""
    db.execute(
        update(PlanJob)
        .where(PlanJob.id == job_id, PlanJob.status == "running")
        .values(status=status, result=result, plot_png=plot_png, error=error, finished_at=utc_now())
    )
    db.execute(update(PlanJob).where(PlanJob.id == job_id).values(seconds=seconds))


def fail_stale_jobs(db: Session, stale_before: datetime, error: str) -> int:
    """Mark running plans whose process has not beaten since ``stale_before`` as failed."""
    statement = (
        update(PlanJob)
        .where(PlanJob.status == "running", PlanJob.heartbeat_at <= stale_before)
        .values(status="failed", error=error, finished_at=utc_now())
    )
    return int(db.execute(statement).rowcount or 0)  # type: ignore[attr-defined]


def study_name(db: Session, study_id: int) -> str | None:
    """The name of the study a plan's human model is fitted from."""
    return db.scalar(select(Study.name).where(Study.id == study_id))
