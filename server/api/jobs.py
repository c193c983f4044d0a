"""Background jobs: submit (validated), list, detail, cancel, retry, delete, live events (SSE)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Request
from fastapi.responses import StreamingResponse
from sqlalchemy import func, select

from server.api.deps import ERRORS, AdminDep, ReviewerDep, SessionDep, SessionRoute, ViewerDep
from server.api.schemas import JobCreate, JobDetail, JobPublic, JobsPublic
from server.domain import jobs
from server.domain.errors import get_or_raise
from server.jobs.kinds import KINDS, check_against_data, describe, estimate_seconds, validate_params
from server.jobs.params import OneOf
from server.jobs.runner import JOB_STATUSES
from storage.models import Job

router = APIRouter(prefix="/api/jobs", tags=["jobs"], responses=ERRORS, route_class=SessionRoute)
JobStatus = Annotated[str, OneOf(JOB_STATUSES)]


@router.post("", response_model=JobDetail, status_code=201)
def submit_job(body: JobCreate, session: SessionDep, who: ReviewerDep) -> Job:
    return jobs.submit(session, body.kind, body.params, who.name)


@router.post("/estimate")
def estimate_job(body: JobCreate, session: SessionDep, _: ViewerDep) -> dict:
    """How long the job would take on this kind of machine (seconds per stage and in total),
    without starting it: for the UI to warn before a long one (and refuse what the data cannot give)."""
    params = validate_params(body.kind, body.params)
    check_against_data(session, body.kind, params)
    return estimate_seconds(body.kind, params)


@router.get("/kinds")
def job_kinds() -> dict:
    """Each job kind as its params model describes it: title, what it does, each parameter's type,
    default, choices or range and help, and the presets (values that replace the defaults when a
    job names the preset). The web UI's job forms are built from this."""
    return {kind: describe(kind) for kind in KINDS}


@router.get("", response_model=JobsPublic)
def list_jobs(
    session: SessionDep,
    status: JobStatus | None = None,
    offset: int = Query(0, ge=0, le=10**9),
    limit: int = Query(50, ge=1, le=500),
) -> JobsPublic:
    query = select(Job) if status is None else select(Job).where(Job.status == status)
    count = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    rows = session.scalars(query.order_by(Job.id.desc()).offset(offset).limit(limit)).all()
    return JobsPublic(data=[JobPublic.model_validate(j) for j in rows], count=count)


@router.get("/{job_id}", response_model=JobDetail)
def get_job(job_id: int, session: SessionDep) -> Job:
    return get_or_raise(session, Job, job_id)


@router.post("/{job_id}/cancel", response_model=JobDetail)
def cancel_job(job_id: int, session: SessionDep, _: ReviewerDep) -> Job:
    """A queued job is cancelled at once; a running one stops at its next progress report."""
    return jobs.cancel(session, job_id)


@router.post("/{job_id}/retry", response_model=JobDetail, status_code=201)
def retry_job(job_id: int, session: SessionDep, who: ReviewerDep) -> Job:
    return jobs.retry(session, job_id, who.name)


@router.delete("/{job_id}", status_code=204)
def delete_job(job_id: int, session: SessionDep, _: AdminDep) -> None:
    """Forget a job that is not running (what it made stays: models and datasets keep no link)."""
    jobs.delete(session, job_id)


@router.get(
    "/{job_id}/events",
    response_class=StreamingResponse,
    responses={200: {"content": {"text/event-stream": {}}, "description": "the job's state at each change"}},
)
async def job_events(job_id: int, request: Request) -> StreamingResponse:
    """Server-Sent Events: the job's state whenever it changes, until it ends."""
    watcher = request.app.state.job_watcher
    if not 0 < job_id < 2**63 or not await watcher.exists(job_id):
        raise HTTPException(404, f"no job with id {job_id}")
    return StreamingResponse(watcher.events(job_id), media_type="text/event-stream")
