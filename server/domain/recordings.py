"""Live capture (robot bridge, 3D view): start → numbered sample chunks → finish → a demo.

Chunks are stored as they arrive, so an unfinished recording survives a restart. A resent chunk
(same sequence number, same samples) is taken once and acknowledged again; a gap is a Conflict.
The recording keeps its chunk and sample counts, so appending or listing never loads the chunks.
"""

from __future__ import annotations

import numpy as np
from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from server.core.records import MAX_DEMO_SECONDS, FormatError, validate_joint_array, validate_rate
from server.core.roles import Principal, check_owner
from server.core.timing import check_times
from server.domain.demos import timed_demo
from server.domain.errors import Conflict, Invalid, get_or_raise
from server.domain.targets import target_from_correction
from server.jobs.snapshot import CORRECTION_TAG
from storage.db import lock_rows
from storage.models import Demo, Recording, RecordingChunk, RobotRun


def start_recording(
    session: Session,
    arm: str,
    rate_hz: float,
    source: str,
    by: str,
    task: str = "grasp-cube",
    condition: dict | None = None,
    correcting: int | None = None,
) -> Recording:
    """An open recording, ``by``'s; ``condition``: the robot's as it began (the bridge reads it),
    kept with the demo it becomes; ``correcting``: the robot run of the same arm it corrects by hand."""
    if correcting is not None:
        run = session.get(RobotRun, correcting)
        if run is None:
            raise Invalid(f"correcting: there is no robot run {correcting}")
        if run.arm != arm:
            raise Invalid(f"correcting: run {correcting} moved the {run.arm} arm, not the {arm}")
        if run.correction_demo_id is not None:
            raise Conflict(f"run {correcting} is already corrected by demo {run.correction_demo_id}")
    recording = Recording(
        arm=arm,
        rate_hz=validate_rate(rate_hz, "rate_hz"),
        source=source,
        task=task,
        condition=condition,
        correcting=correcting,
        created_by=by,
    )
    session.add(recording)
    session.commit()
    return recording


def _open(session: Session, recording_id: int, by: Principal) -> Recording:
    """The open recording, locked until the caller commits: appends, finish and discard of one
    recording run one at a time, so none of them acts on a count another is changing. Only the
    one who started it (or a reviewer) may add to it, finish it or discard it."""
    lock_rows(session, Recording, [recording_id])
    recording = get_or_raise(session, Recording, recording_id)
    session.refresh(recording)  # what the lock's holder before us committed
    check_owner(by, recording.created_by, f"recording {recording_id}")
    if recording.status != "open":
        raise Conflict(f"recording {recording_id} is {recording.status}")
    return recording


def append_samples(session: Session, recording_id: int, by: Principal, seq: int, samples, times=None) -> Recording:
    """Chunk ``seq`` of samples ``(n,5)``, with ``times`` ``(n,)`` s when each was taken (all of a
    recording's chunks carry times, or none does)."""
    recording = _open(session, recording_id, by)
    array = validate_joint_array(recording.arm, samples, f"chunk {seq}")  # type: ignore[arg-type]
    if seq < recording.chunk_count:
        stored = session.get(RecordingChunk, (recording_id, seq))
        if stored is None or stored.array.shape != array.shape or not np.allclose(stored.array, array, atol=1e-6):
            raise Conflict(f"chunk {seq} was already received with different samples")
        return recording
    previous = session.get(RecordingChunk, (recording_id, seq - 1)) if seq else None
    if previous is not None and (previous.times is None) != (times is None):
        raise FormatError(f"chunk {seq}: a recording's chunks all carry their samples' times, or none does")
    if times is not None:
        last = previous.sample_times[-1] if previous is not None and previous.sample_times is not None else None
        times = check_times(times, len(array), f"chunk {seq}", after=last)
    if seq > recording.chunk_count:
        raise Conflict(f"chunk {seq} leaves a gap: the next expected chunk is {recording.chunk_count}")
    limit = int(MAX_DEMO_SECONDS * recording.rate_hz)
    if recording.sample_count + len(array) > limit:
        raise FormatError(f"chunk {seq}: the recording would pass {limit} samples ({MAX_DEMO_SECONDS / 60:g} min)")
    chunk = RecordingChunk(recording_id=recording_id, seq=seq)
    chunk.array = array
    chunk.times = None if times is None else np.asarray(times, "<f8").tobytes()
    session.add(chunk)
    recording.chunk_count += 1
    recording.sample_count += len(array)
    session.commit()
    return recording


def finish_recording(
    session: Session, recording_id: int, by: Principal, tags: list[str] | None = None, notes: str = ""
) -> Demo:
    """The recording's samples as a demo, with ``tags`` and ``notes`` from the start (one commit:
    nobody sees the demo without them); the demo is its recorder's."""
    recording = _open(session, recording_id, by)
    if not recording.chunk_count:
        raise Conflict(f"recording {recording_id} has no samples")
    chunks = session.scalars(
        select(RecordingChunk).where(RecordingChunk.recording_id == recording_id).order_by(RecordingChunk.seq)
    ).all()
    samples = np.concatenate([c.array for c in chunks])
    times = [c.sample_times for c in chunks]
    demo = timed_demo(
        recording.arm,
        recording.rate_hz,
        samples,
        None if times[0] is None else np.concatenate(times),  # type: ignore[arg-type]
        "samples",
        source=recording.source,
        task=recording.task,
        created_by=recording.created_by,
        tags=list(tags or []) + ([CORRECTION_TAG] if recording.correcting else []),
        notes="; ".join(
            filter(None, (notes, f"corrects robot run {recording.correcting}" if recording.correcting else ""))
        ),
        meta={"recording_id": recording.id}
        | ({} if recording.condition is None else {"robot_condition": recording.condition})
        | ({} if recording.correcting is None else {"correction_of": recording.correcting}),
    )
    session.add(demo)
    session.flush()
    recording.status, recording.demo_id = "finished", demo.id
    if recording.correcting is not None:
        run = session.get(RobotRun, recording.correcting)
        if run is not None and run.correction_demo_id is None:
            run.correction_demo_id = demo.id
            made = target_from_correction(session, run, samples[-1], demo.id, recording.created_by)
            demo.notes = "; ".join(filter(None, (demo.notes, made)))
    _drop_chunks(session, recording)
    session.commit()
    return demo


def discard_recording(session: Session, recording_id: int, by: Principal) -> Recording:
    recording = _open(session, recording_id, by)
    recording.status = "discarded"
    _drop_chunks(session, recording)
    session.commit()
    return recording


def _drop_chunks(session: Session, recording: Recording) -> None:
    session.execute(delete(RecordingChunk).where(RecordingChunk.recording_id == recording.id))


def save_samples_as_demo(
    session: Session,
    arm: str,
    samples: np.ndarray,
    rate_hz: float,
    source: str,
    by: Principal,
    tags: list[str] | None = None,
    notes: str = "",
) -> Demo:
    """Samples ``(T,5)`` captured in one go (the 3D view) through the same path as a live recording."""
    recording = start_recording(session, arm, rate_hz, source, by.name)
    chunk = max(1, round(rate_hz))  # one second per chunk
    for seq, start in enumerate(range(0, len(samples), chunk)):
        append_samples(session, recording.id, by, seq, samples[start : start + chunk])
    return finish_recording(session, recording.id, by, tags, notes)
