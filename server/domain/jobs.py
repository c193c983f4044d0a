"""Background jobs as the user drives them: submit (validated against the data), cancel, retry,
delete. Each transition reads the job under its row lock, so a worker claiming or finishing it at
the same moment is seen, never overwritten."""

from __future__ import annotations

from datetime import UTC, datetime

from sqlalchemy.orm import Session

from server.domain.errors import Conflict, NotFound
from server.jobs.kinds import check_against_data, validate_params
from server.jobs.runner import TERMINAL
from storage.db import lock_rows
from storage.models import Job, storable_id

RETRYABLE = ("failed", "cancelled", "interrupted")


def submit(session: Session, kind: str, params: dict, by: str) -> Job:
    """A queued job with its params checked and defaults filled in (InvalidParams names every bad
    one); refused before it waits in the queue when the data cannot give what it asks for."""
    checked = validate_params(kind, params)
    check_against_data(session, kind, checked)
    job = Job(kind=kind, params=checked.model_dump(), log=[f"queued {kind} by {by}"], created_by=by)
    session.add(job)
    session.commit()
    return job


def _locked(session: Session, job_id: int) -> Job:
    lock_rows(session, Job, [job_id])
    job = session.get(Job, job_id, populate_existing=True) if storable_id(job_id) else None
    if job is None:
        raise NotFound(f"no job with id {job_id}")
    return job


def cancel(session: Session, job_id: int) -> Job:
    """A queued job is cancelled at once; a running one is asked to stop (its worker does, at its
    next progress report); a finished one is a Conflict."""
    job = _locked(session, job_id)
    if job.status in TERMINAL:
        raise Conflict(f"job {job_id} already {job.status}")
    if job.status == "queued":
        job.status, job.message, job.finished_at = "cancelled", "cancelled before it started", datetime.now(UTC)
    else:
        job.cancel_requested = True
    session.commit()
    return job


def retry(session: Session, job_id: int, by: str) -> Job:
    """A new job with the same kind and params as a failed, cancelled or interrupted one."""
    old = _locked(session, job_id)
    if old.status not in RETRYABLE:
        raise Conflict(f"job {job_id} is {old.status}: only failed, cancelled or interrupted jobs retry")
    job = Job(kind=old.kind, params=old.params, log=[f"retry of job {old.id} by {by}"], created_by=by)
    session.add(job)
    session.commit()
    return job


def delete(session: Session, job_id: int) -> None:
    """Forget a job that is not running (what it made stays: models and datasets keep no link)."""
    job = _locked(session, job_id)
    if job.status == "running":
        raise Conflict(f"job {job_id} is running: cancel it first")
    session.delete(job)
    session.commit()
