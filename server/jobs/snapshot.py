"""The data a job learns from, as one frozen value: every demo with its content hash, labels and
trim; every target with its joints and observations; the robot runs that calibration reads; and
the newest calibration.

Training reads its data from this value and nowhere else, whether the value was taken now
(``DataSnapshot.now``) or stored when an earlier job began (``DataSnapshot.stored``). So a model
trained again from its snapshot, with the same seed, is the same model to the bit, however the
demos were relabelled since. A stored snapshot holds no samples. Each demo's samples are read from
the demo itself, checked against the hash the snapshot keeps, or from ``kept_samples`` once the demo
is deleted (``keep_samples``). Two jobs on unchanged data share one snapshot row.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session, selectinload

from server.learning.dataset import ArmData, arm_data_from_records
from server.robot.kinematics import ARMS
from server.robot.robot_model import URDF_MODEL, RobotModel
from storage.models import (
    Calibration,
    DatasetSnapshot,
    Demo,
    DemoSamples,
    KeptSamples,
    Model,
    RobotRun,
    Target,
    demo_content_sha256,
    used_samples,
)

CORRECTION_TAG = "correction"  # a demo correcting a robot run by hand (server.domain.recordings)
LABELS = ("status", "task", "tags", "notes", "segments", "trim")  # what a snapshot's diff compares


@dataclass(frozen=True)
class DemoEntry:
    """A demo as a snapshot holds it (the attributes ``storage.models.used_span`` reads)."""

    id: int
    arm: str
    rate_hz: float
    sha256: str
    sample_count: int
    source: str
    status: str
    task: str
    tags: list[str]
    notes: str
    segments: list[dict[str, Any]]
    trim_start_s: float | None
    trim_end_s: float | None
    created_by: str

    @property
    def trim(self) -> list[float] | None:
        return None if self.trim_start_s is None or self.trim_end_s is None else [self.trim_start_s, self.trim_end_s]

    def labels(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in LABELS}


def demo_entry(demo: Demo) -> dict[str, Any]:
    return {
        "id": demo.id,
        "arm": demo.arm,
        "rate_hz": demo.rate_hz,
        "sha256": demo.content_sha256,
        "sample_count": demo.sample_count,
        "source": demo.source,
        "status": demo.status,
        "task": demo.task,
        "tags": list(demo.tags),
        "notes": demo.notes,
        "segments": list(demo.segments),
        "trim_start_s": demo.trim_start_s,
        "trim_end_s": demo.trim_end_s,
        "created_by": demo.created_by,
    }


def snapshot_content(session: Session) -> dict[str, Any]:
    """Everything a job may learn from, as it is now: JSON, floats written exactly (float32
    joints as the float64 that holds them)."""
    demos = [demo_entry(d) for d in session.scalars(select(Demo).order_by(Demo.id))]
    targets = [
        {
            "id": t.id,
            "arm": t.arm,
            "joints": [float(v) for v in t.array],
            "observations": [o.row for o in t.observations],
            "created_by": t.created_by,
        }
        for t in session.scalars(select(Target).options(selectinload(Target.observations)).order_by(Target.id))
    ]
    seen = select(RobotRun).where(RobotRun.seen_before.is_not(None), RobotRun.seen_after.is_not(None))
    runs = [
        {
            "id": r.id,
            "arm": r.arm,
            "final_joints": r.final_joints,
            "seen_before": r.seen_before,
            "seen_after": r.seen_after,
        }
        for r in session.scalars(seen.order_by(RobotRun.id))
    ]
    newest = session.scalars(select(Calibration).order_by(Calibration.id.desc()).limit(1)).first()
    calibration = (
        None
        if newest is None
        else {
            "id": newest.id,
            "deviations": newest.deviations,
            "target_ids": newest.target_ids,
            "inputs_sha256": newest.inputs_sha256,
        }
    )
    return {"demos": demos, "targets": targets, "runs": runs, "calibration": calibration}


def content_sha256(content: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(content, sort_keys=True, allow_nan=False).encode()).hexdigest()


SampleReader = Callable[[DemoEntry], np.ndarray]


def stored_samples(session: Session) -> SampleReader:
    """Reads a snapshot's demo's samples ``(T,5)``: from the demo while it lives (if its samples
    are still the ones the snapshot names), else from those kept when it was deleted."""

    def read(entry: DemoEntry) -> np.ndarray:
        row = session.get(DemoSamples, entry.id) or session.get(KeptSamples, entry.id)
        if row is None or demo_content_sha256(entry.arm, entry.rate_hz, row.data) != entry.sha256:
            raise LookupError(f"demo {entry.id}'s samples ({entry.sha256[:12]}…) are no longer stored")
        return row.array

    return read


class DataSnapshot:
    """The data a job learns from (see the module's docstring)."""

    def __init__(self, content: dict[str, Any], samples: SampleReader, row: DatasetSnapshot | None = None) -> None:
        self.content, self.samples, self.row = content, samples, row
        self.demo_entries = [DemoEntry(**d) for d in content["demos"]]

    @classmethod
    def now(cls, session: Session) -> DataSnapshot:
        return cls(snapshot_content(session), stored_samples(session))

    @classmethod
    def stored(cls, session: Session, row: DatasetSnapshot) -> DataSnapshot:
        return cls(row.content, stored_samples(session), row)

    @property
    def id(self) -> int | None:
        return None if self.row is None else self.row.id

    def demos(self, arm: str | None = None) -> list[DemoEntry]:
        return [d for d in self.demo_entries if arm is None or d.arm == arm]

    def usable_demos(self, arm: str) -> list[DemoEntry]:
        """The demos templates and training learn from: not rejected, no corrections."""
        return [d for d in self.demos(arm) if d.status != "rejected" and CORRECTION_TAG not in d.tags]

    def usable_targets(self, arm: str) -> list[dict[str, Any]]:
        """The arm's targets with at least one observation, by id."""
        return [t for t in self.content["targets"] if t["arm"] == arm and t["observations"]]

    def targets_per_arm(self) -> dict[str, int]:
        return {arm: len(self.usable_targets(arm)) for arm in ARMS}

    def target_ids(self, arm: str) -> list[int]:
        """The database ids of ``arm_data``'s targets, by their index there."""
        return [t["id"] for t in self.usable_targets(arm)]

    def arm_data(self, arm: str, robot: RobotModel = URDF_MODEL) -> ArmData:
        """One arm's usable data as the learning library reads it; ``robot`` the planner's model.

        How training weighs a correction (a demo in which the teacher moved the hand from where
        a run left it onto the mark): its end is a target like a taught one, and its motion is
        left out of the templates and the augmentation, which shape reaches from the rest posture
        (a correction starts near the goal, wherever the run stopped)."""
        demos = [(used_samples(d, self.samples(d)), d.rate_hz) for d in self.usable_demos(arm)]
        targets = [(np.asarray(t["joints"], np.float32), t["observations"]) for t in self.usable_targets(arm)]
        return arm_data_from_records(arm, demos, targets, robot=robot)  # type: ignore[arg-type]

    def runs(self, arm: str) -> list[dict[str, Any]]:
        return [r for r in self.content["runs"] if r["arm"] == arm]

    @property
    def calibration(self) -> dict[str, Any] | None:
        return self.content["calibration"]


def as_demos(data: DataSnapshot, arm: str | None = None, status: str | None = None) -> list[Demo]:
    """The snapshot's demos (of ``arm``, with ``status``) as they were, as Demo rows that are not
    in the database (for an export: their samples read from the store)."""
    out = []
    for entry in data.demos(arm):
        if status is not None and entry.status != status:
            continue
        fields = {k: v for k, v in asdict(entry).items() if k not in ("sha256", "sample_count")}
        demo = Demo(**fields, meta={"snapshot": data.id})
        demo.array = data.samples(entry)
        out.append(demo)
    return out


def learned_from(session: Session, model: Model) -> DataSnapshot:
    """The data ``model`` learned from: its snapshot, or (a model from before snapshots) the data
    now."""
    row = None if model.snapshot_id is None else session.get(DatasetSnapshot, model.snapshot_id)
    return DataSnapshot.now(session) if row is None else DataSnapshot.stored(session, row)


def save_snapshot(session: Session, data: DataSnapshot, by: str) -> DatasetSnapshot:
    """Store ``data`` (taken ``now``) as a snapshot, or find the stored one with the same content:
    two jobs on unchanged data share it."""
    digest = content_sha256(data.content)
    row = session.scalars(select(DatasetSnapshot).where(DatasetSnapshot.sha256 == digest).limit(1)).first()
    if row is None:
        row = DatasetSnapshot(arms=list(ARMS), content=data.content, sha256=digest, created_by=by)
        session.add(row)
        session.flush()
    data.row = row
    return row


def keep_samples(session: Session, demo_ids: list[int]) -> None:
    """Before these demos are deleted, keep the samples of each (under its id, which is never
    reused) if any snapshot exists that could name it: a model's data must stay readable after
    its demos go. (Samples never change while a demo lives, so nothing else needs keeping.)"""
    if not session.scalar(select(func.count()).select_from(DatasetSnapshot)):
        return
    rows = session.execute(select(DemoSamples).where(DemoSamples.demo_id.in_(demo_ids))).scalars()
    for row in rows:
        session.add(KeptSamples(demo_id=row.demo_id, data=row.data, shape=row.shape))
    session.flush()


def snapshot_diff(then: DataSnapshot, now: DataSnapshot, arms: tuple[str, ...] = ARMS) -> dict[str, Any]:
    """What changed in the data of ``arms`` from ``then`` to ``now``: demos added, removed, or
    with other samples or labels (each changed field as ``[then, now]``), the same of targets
    (joints, observations), and whether the newest calibration is another."""

    def demos_of(data: DataSnapshot) -> dict[int, DemoEntry]:
        return {d.id: d for d in data.demo_entries if d.arm in arms}

    def targets_of(data: DataSnapshot) -> dict[int, dict[str, Any]]:
        return {t["id"]: t for t in data.content["targets"] if t["arm"] in arms}

    old, new = demos_of(then), demos_of(now)
    changed = []
    for demo_id in sorted(old.keys() & new.keys()):
        a, b = old[demo_id], new[demo_id]
        fields = {k: [v, b.labels()[k]] for k, v in a.labels().items() if v != b.labels()[k]}
        if a.sha256 != b.sha256:
            fields["samples"] = [a.sha256[:12], b.sha256[:12]]
        if fields:
            changed.append({"id": demo_id, "fields": fields})
    old_targets, new_targets = targets_of(then), targets_of(now)
    changed_targets = []
    for target_id in sorted(old_targets.keys() & new_targets.keys()):
        was, is_now = old_targets[target_id], new_targets[target_id]
        moved = {k: [was[k], is_now[k]] for k in ("joints", "observations") if was[k] != is_now[k]}
        if moved:
            changed_targets.append({"id": target_id, "fields": moved})
    calibration = [(c or {}).get("id") for c in (then.calibration, now.calibration)]
    return {
        "demos": {
            "added": sorted(new.keys() - old.keys()),
            "removed": sorted(old.keys() - new.keys()),
            "changed": changed,
        },
        "targets": {
            "added": sorted(new_targets.keys() - old_targets.keys()),
            "removed": sorted(old_targets.keys() - new_targets.keys()),
            "changed": changed_targets,
        },
        "calibration": {"then": calibration[0], "now": calibration[1], "changed": calibration[0] != calibration[1]},
    }


def demos_changed(diff: dict[str, Any]) -> int:
    """How many demos a ``snapshot_diff`` names: added, removed or changed."""
    demos = diff["demos"]
    return len(demos["added"]) + len(demos["removed"]) + len(demos["changed"])


def arm_sha256(data: DataSnapshot, arms: tuple[str, ...]) -> str:
    """A fingerprint of what a model of ``arms`` learns from in ``data``: its demos (samples and
    labels), its targets and the calibration. Equal for two snapshots exactly when that data is."""
    content = {
        "demos": [d for d in data.content["demos"] if d["arm"] in arms],
        "targets": [t for t in data.content["targets"] if t["arm"] in arms],
        "runs": [r for r in data.content["runs"] if r["arm"] in arms],
        "calibration": data.calibration,
    }
    return content_sha256(content)
