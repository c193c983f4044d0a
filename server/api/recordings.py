"""Live capture over HTTP (the bridge): start → numbered sample chunks → finish → a demo.

The operations are ``server.domain.recordings``'s; a resent chunk is acknowledged again, a gap is 409.
"""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter
from sqlalchemy import select

from server.api.deps import ERRORS, SessionDep, SessionRoute, TeacherDep
from server.api.schemas import DemoPublic, RecordingChunkIn, RecordingCreate, RecordingFinish, RecordingPublic
from server.domain import recordings
from server.domain.errors import get_or_raise
from storage.models import Demo, Recording

router = APIRouter(prefix="/api/recordings", tags=["recordings"], responses=ERRORS, route_class=SessionRoute)


@router.post("", response_model=RecordingPublic, status_code=201)
def start_recording(body: RecordingCreate, session: SessionDep, who: TeacherDep) -> Recording:
    condition = None if body.condition is None else body.condition.model_dump()
    return recordings.start_recording(
        session, body.arm, body.rate_hz, body.source, who.name, body.task, condition, body.correcting
    )


@router.get("", response_model=list[RecordingPublic])
def list_recordings(
    session: SessionDep, status: Literal["open", "finished", "discarded"] | None = None
) -> list[Recording]:
    query = select(Recording).order_by(Recording.id)
    return list(session.scalars(query if status is None else query.where(Recording.status == status)))


@router.get("/{recording_id}", response_model=RecordingPublic)
def get_recording(recording_id: int, session: SessionDep) -> Recording:
    return get_or_raise(session, Recording, recording_id)


@router.post("/{recording_id}/samples", response_model=RecordingPublic)
def append_samples(recording_id: int, body: RecordingChunkIn, session: SessionDep, who: TeacherDep) -> Recording:
    return recordings.append_samples(session, recording_id, who, body.seq, body.samples, body.times)


@router.post("/{recording_id}/finish", response_model=DemoPublic, status_code=201)
def finish_recording(
    recording_id: int, session: SessionDep, who: TeacherDep, labels: RecordingFinish | None = None
) -> Demo:
    """The recording as a demo, with ``labels`` stored in the same commit (the bridge's session
    tags, ``interrupted`` and why)."""
    labels = labels or RecordingFinish()
    return recordings.finish_recording(session, recording_id, who, labels.tags, labels.notes)


@router.post("/{recording_id}/discard", response_model=RecordingPublic)
def discard_recording(recording_id: int, session: SessionDep, who: TeacherDep) -> Recording:
    return recordings.discard_recording(session, recording_id, who)
