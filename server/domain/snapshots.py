"""What a model learned from, in words and exactly: its snapshot's demos and labels, what has
changed in the data since, and whether two models learned from the same data."""

from __future__ import annotations

from typing import Any

from sqlalchemy.orm import Session

from server.domain.demos import export_rows
from server.domain.errors import get_or_raise
from server.jobs.snapshot import (
    CORRECTION_TAG,
    DataSnapshot,
    arm_sha256,
    as_demos,
    demos_changed,
    snapshot_diff,
)
from server.robot.kinematics import ARMS
from storage.artifacts import ArtifactStore
from storage.models import DatasetSnapshot, Model


def model_arms(model: Model) -> tuple[str, ...]:
    """The arms whose data a model learns from: its own, or both for the hand selector."""
    return (model.arm,) if model.arm else ARMS


def model_snapshot(session: Session, model: Model) -> DataSnapshot | None:
    row = None if model.snapshot_id is None else session.get(DatasetSnapshot, model.snapshot_id)
    return None if row is None else DataSnapshot.stored(session, row)


def arm_counts(data: DataSnapshot, arm: str) -> dict[str, int]:
    demos = data.demos(arm)
    kept = [d for d in demos if d.status != "rejected"]
    return {
        "demos": len(demos),
        "used": len(data.usable_demos(arm)),
        "rejected": len(demos) - len(kept),
        "corrections": sum(CORRECTION_TAG in d.tags for d in kept),
        "targets": len(data.usable_targets(arm)),
    }


def model_data(session: Session, model_id: int) -> dict[str, Any]:
    """What model ``model_id`` learned from, and what changed since: its snapshot, the demos of
    each arm it used (of how many; how many rejected), the changes since (``snapshot_diff``), and
    a sentence that says it all: "trained on 92 of 96 demos of the left arm (4 rejected) ·
    snapshot 14 · 3 demos changed since"."""
    model = get_or_raise(session, Model, model_id)
    data = model_snapshot(session, model)
    if data is None:
        return {
            "model_id": model.id,
            "snapshot_id": None,
            "arms": {},
            "changed_since": None,
            "diff": None,
            "data_sha256": None,
            "sentence": "trained before its data was kept: what it learned from is not known exactly",
        }
    arms = model_arms(model)
    counts = {arm: arm_counts(data, arm) for arm in arms}
    diff = snapshot_diff(data, DataSnapshot.now(session), arms)
    changed = demos_changed(diff)
    parts = []
    for arm, c in counts.items():
        left_out = [f"{c['rejected']} rejected"] * bool(c["rejected"])
        left_out += [f"{c['corrections']} corrections"] * bool(c["corrections"])
        why = f" ({', '.join(left_out)})" if left_out else ""
        parts.append(f"{c['used']} of {c['demos']} demos of the {arm} arm{why}")
    since = "nothing changed since" if not changed else f"{changed} demo{'s' * (changed != 1)} changed since"
    targets_changed = sum(len(v) for v in diff["targets"].values())
    if targets_changed:
        since += f", {targets_changed} target{'s' * (targets_changed != 1)}"
    return {
        "model_id": model.id,
        "snapshot_id": data.id,
        "arms": counts,
        "changed_since": changed,
        "diff": diff,
        "data_sha256": arm_sha256(data, arms),
        "sentence": f"trained on {' and '.join(parts)} · snapshot {data.id} · {since}",
    }


def same_data(session: Session, models: list[Model]) -> dict[str, Any]:
    """Whether ``models`` (of one arm) learned from the same data: the same demos with the same
    samples and labels, targets and calibration (their snapshots' fingerprints for that arm)."""
    prints: dict[int, str | None] = {}
    for model in models:
        data = model_snapshot(session, model)
        prints[model.id] = None if data is None else arm_sha256(data, model_arms(model))
    if None in prints.values():
        unknown = [i for i, p in prints.items() if p is None]
        return {"same": None, "why": f"model {unknown[0]} was trained before its data was kept", "snapshots": {}}
    same = len(set(prints.values())) == 1
    snapshots = {m.id: m.snapshot_id for m in models}
    if same:
        return {"same": True, "why": "the same demos, labels, targets and calibration", "snapshots": snapshots}
    first, second = (model_snapshot(session, m) for m in models[:2])
    diff = snapshot_diff(first, second, model_arms(models[0]))  # type: ignore[arg-type]
    counted = demos_changed(diff)
    why = (
        f"different data: {counted} demo{'s' * (counted != 1)} differ between models {models[0].id} and {models[1].id}"
    )
    return {"same": False, "why": why, "snapshots": snapshots, "diff": diff}


def export_snapshot(
    session: Session,
    format: str,
    snapshot_id: int,
    artifacts: ArtifactStore,
    arm: str | None = None,
    status: str | None = None,
) -> bytes:
    """A snapshot's demos (of ``arm``, with ``status``), with their labels and trims as they were
    when it was taken, as one file in ``format``."""
    data = DataSnapshot.stored(session, get_or_raise(session, DatasetSnapshot, snapshot_id))
    return export_rows(session, format, as_demos(data, arm, status), artifacts)
