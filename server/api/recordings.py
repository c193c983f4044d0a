"""Live capture (robot bridge, simulator): start → numbered sample chunks → finish → a demo.

Chunks are stored as they arrive, so an unfinished recording survives a restart. A resent chunk
(same sequence number) is accepted once and acknowledged again; a gap is refused with 409.
"""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter, Depends, HTTPException

from server.api.demos import demo_public, new_demo
from server.api.deps import SessionDep, get_or_404, require_token
from server.api.schemas import DemoPublic, RecordingChunkIn, RecordingCreate, RecordingPublic
from server.formats import FormatError, validate_joint_array, validate_rate
from storage.models import Recording, RecordingChunk

router = APIRouter(prefix="/api/recordings", tags=["recordings"], dependencies=[Depends(require_token)])


def recording_public(recording: Recording) -> RecordingPublic:
    return RecordingPublic(
        id=recording.id,
        arm=recording.arm,
        rate_hz=recording.rate_hz,
        source=recording.source,
        status=recording.status,
        chunks=len(recording.chunks),
        samples=sum(c.array.shape[0] for c in recording.chunks),
        demo_id=recording.demo_id,
    )


def _open(session, recording_id: int) -> Recording:
    recording = get_or_404(session, Recording, recording_id)
    if recording.status != "open":
        raise HTTPException(409, f"recording {recording_id} is {recording.status}")
    return recording


@router.post("", response_model=RecordingPublic, status_code=201)
def start_recording(body: RecordingCreate, session: SessionDep) -> RecordingPublic:
    try:
        rate = validate_rate(body.rate_hz, "rate_hz")
    except FormatError as error:
        raise HTTPException(422, str(error)) from None
    recording = Recording(arm=body.arm, rate_hz=rate, source=body.source, task=body.task)
    session.add(recording)
    session.commit()
    return recording_public(recording)


@router.get("", response_model=list[RecordingPublic])
def list_recordings(session: SessionDep, status: str | None = None) -> list[RecordingPublic]:
    rows = session.query(Recording).order_by(Recording.id).all()
    return [recording_public(r) for r in rows if status is None or r.status == status]


@router.get("/{recording_id}", response_model=RecordingPublic)
def get_recording(recording_id: int, session: SessionDep) -> RecordingPublic:
    return recording_public(get_or_404(session, Recording, recording_id))


@router.post("/{recording_id}/samples", response_model=RecordingPublic)
def append_samples(recording_id: int, body: RecordingChunkIn, session: SessionDep) -> RecordingPublic:
    recording = _open(session, recording_id)
    try:
        samples = validate_joint_array(recording.arm, body.samples, f"chunk {body.seq}")  # type: ignore[arg-type]
    except FormatError as error:
        raise HTTPException(422, str(error)) from None
    expected = len(recording.chunks)
    if body.seq < expected:
        stored = recording.chunks[body.seq].array
        if stored.shape != samples.shape or not np.allclose(stored, samples, atol=1e-6):
            raise HTTPException(409, f"chunk {body.seq} was already received with different samples")
        return recording_public(recording)
    if body.seq > expected:
        raise HTTPException(409, f"chunk {body.seq} leaves a gap: the next expected chunk is {expected}")
    chunk = RecordingChunk(seq=body.seq)
    chunk.array = samples
    recording.chunks.append(chunk)
    session.commit()
    return recording_public(recording)


@router.post("/{recording_id}/finish", response_model=DemoPublic, status_code=201)
def finish_recording(recording_id: int, session: SessionDep) -> DemoPublic:
    recording = _open(session, recording_id)
    if not recording.chunks:
        raise HTTPException(409, f"recording {recording_id} has no samples")
    samples = np.concatenate([c.array for c in recording.chunks])
    try:
        demo = new_demo(
            recording.arm,
            recording.rate_hz,
            samples,
            "samples",
            source=recording.source,
            task=recording.task,
            meta={"recording_id": recording.id},
        )
    except FormatError as error:
        raise HTTPException(422, str(error)) from None
    session.add(demo)
    session.flush()
    recording.status, recording.demo_id = "finished", demo.id
    recording.chunks.clear()
    session.commit()
    return demo_public(demo)


@router.post("/{recording_id}/discard", response_model=RecordingPublic)
def discard_recording(recording_id: int, session: SessionDep) -> RecordingPublic:
    recording = _open(session, recording_id)
    recording.status = "discarded"
    recording.chunks.clear()
    session.commit()
    return recording_public(recording)
