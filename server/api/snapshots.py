"""Dataset snapshots: what a training job learned from, exactly, and what changed since. A job
re-trains from one with ``params.snapshot``; an export takes one with ``snapshot``."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from fastapi import APIRouter
from pydantic import BaseModel

from server.api.deps import ERRORS, SessionDep, SessionRoute
from server.domain.errors import get_or_raise
from server.domain.snapshots import arm_counts
from server.jobs.snapshot import DataSnapshot, snapshot_diff
from server.robot.kinematics import ARMS
from storage.models import DatasetSnapshot

router = APIRouter(prefix="/api/snapshots", tags=["snapshots"], responses=ERRORS, route_class=SessionRoute)


class SnapshotPublic(BaseModel):
    id: int
    created_at: datetime
    created_by: str
    sha256: str  # equal for two snapshots exactly when their data is
    arms: dict[str, dict[str, int]]  # per arm: demos, used, rejected, corrections, targets
    calibration_id: int | None
    demos: list[dict[str, Any]]  # each demo as it was: id, arm, content hash, labels, trim, who recorded it


class SnapshotDiff(BaseModel):
    """From a snapshot to the data now: demos and targets added, removed, changed (each field as
    ``[then, now]``), and the calibration."""

    snapshot_id: int
    demos: dict[str, list[Any]]
    targets: dict[str, list[Any]]
    calibration: dict[str, Any]


@router.get("/{snapshot_id}", response_model=SnapshotPublic)
def get_snapshot(snapshot_id: int, session: SessionDep) -> SnapshotPublic:
    row = get_or_raise(session, DatasetSnapshot, snapshot_id)
    data = DataSnapshot.stored(session, row)
    return SnapshotPublic(
        id=row.id,
        created_at=row.created_at,
        created_by=row.created_by,
        sha256=row.sha256,
        arms={arm: arm_counts(data, arm) for arm in ARMS},
        calibration_id=None if data.calibration is None else data.calibration["id"],
        demos=row.content["demos"],
    )


@router.get("/{snapshot_id}/diff", response_model=SnapshotDiff)
def diff_since(snapshot_id: int, session: SessionDep) -> SnapshotDiff:
    """What changed in the data since the snapshot was taken."""
    data = DataSnapshot.stored(session, get_or_raise(session, DatasetSnapshot, snapshot_id))
    return SnapshotDiff(snapshot_id=snapshot_id, **snapshot_diff(data, DataSnapshot.now(session)))
