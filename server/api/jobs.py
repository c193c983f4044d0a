"""Background jobs: submit (validated), list, detail, cancel, retry, live events (SSE)."""

from __future__ import annotations

import asyncio
import json
from datetime import UTC, datetime

from fastapi import APIRouter, Depends, HTTPException, Query, Request
from fastapi.responses import StreamingResponse
from sqlalchemy import func, select

from server.api.deps import SessionDep, get_or_404, require_token
from server.api.schemas import JobCreate, JobDetail, JobPublic, JobsPublic
from server.jobs.kinds import validate_params
from server.jobs.runner import TERMINAL
from storage.models import Job

router = APIRouter(prefix="/api/jobs", tags=["jobs"], dependencies=[Depends(require_token)])


@router.post("", response_model=JobDetail, status_code=201)
def submit_job(body: JobCreate, session: SessionDep) -> Job:
    try:
        params = validate_params(body.kind, body.params)
    except ValueError as error:
        raise HTTPException(422, str(error)) from None
    job = Job(kind=body.kind, params=params, log=[f"queued {body.kind}"])
    session.add(job)
    session.commit()
    return job


@router.get("", response_model=JobsPublic)
def list_jobs(
    session: SessionDep,
    status: str | None = None,
    offset: int = Query(0, ge=0, le=10**9),
    limit: int = Query(50, ge=1, le=500),
) -> JobsPublic:
    query = select(Job) if status is None else select(Job).where(Job.status == status)
    count = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    rows = session.scalars(query.order_by(Job.id.desc()).offset(offset).limit(limit)).all()
    return JobsPublic(data=[JobPublic.model_validate(j) for j in rows], count=count)


@router.get("/{job_id}", response_model=JobDetail)
def get_job(job_id: int, session: SessionDep) -> Job:
    return get_or_404(session, Job, job_id)


@router.post("/{job_id}/cancel", response_model=JobDetail)
def cancel_job(job_id: int, session: SessionDep) -> Job:
    job = get_or_404(session, Job, job_id)
    if job.status in TERMINAL:
        raise HTTPException(409, f"job {job_id} already {job.status}")
    if job.status == "queued":
        job.status, job.message, job.finished_at = "cancelled", "cancelled before it started", datetime.now(UTC)
    else:
        job.cancel_requested = True  # the worker stops at its next progress report
    session.commit()
    return job


@router.post("/{job_id}/retry", response_model=JobDetail, status_code=201)
def retry_job(job_id: int, session: SessionDep) -> Job:
    old = get_or_404(session, Job, job_id)
    if old.status not in ("failed", "cancelled", "interrupted"):
        raise HTTPException(409, f"job {job_id} is {old.status}: only failed, cancelled or interrupted jobs retry")
    job = Job(kind=old.kind, params=old.params, log=[f"retry of job {old.id}"])
    session.add(job)
    session.commit()
    return job


@router.get("/{job_id}/events")
async def job_events(job_id: int, request: Request, session: SessionDep) -> StreamingResponse:
    """Server-Sent Events: the job's state whenever it changes, until it ends."""
    get_or_404(session, Job, job_id)
    sessions = request.app.state.sessions

    async def stream():
        last = None
        while not await request.is_disconnected():
            with sessions() as s:
                job = JobDetail.model_validate(s.get(Job, job_id)).model_dump(mode="json")
            state = json.dumps(job)
            if state != last:
                last = state
                yield f"event: job\ndata: {state}\n\n"
            if job["status"] in TERMINAL:
                return
            await asyncio.sleep(0.5)

    return StreamingResponse(stream(), media_type="text/event-stream")
