"""Predict: the hand selector picks the arm, that arm's serving generator (the accepted one, else
the newest not rejected) makes the trajectory from the observation and the arm's current joints
(its final posture refined onto the seen mark when the model was trained to be), and the safety
filter checks it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.core.records import DemoRecord, LabelledDemo, validate_joint_array, validate_observation
from server.domain.demos import target_label
from server.domain.errors import Conflict
from server.domain.robot_runs import execution_correction
from server.learning.pipeline import policy_from_meta
from server.learning.safety import check_trajectory
from server.robot.camera import CameraModel
from server.robot.kinematics import ARMS, Arm, as_arm, rest_posture
from server.serving import NoModel, Served, generator_of, serving_policy, serving_records, serving_row, serving_selector
from storage.artifacts import ArtifactStore
from storage.models import Model, Target


@dataclass
class Prediction:
    arm: Arm
    trajectory: np.ndarray  # (S,5), after the safety filter
    duration_s: float
    safety: dict[str, Any]
    generator_id: int
    selector_id: int
    generator_name: str  # what the Robot page shows: "gru #12 (left)"
    selector_name: str
    planned_with: str  # the robot model the generator plans with: "calibration 3", "the URDF"
    coverage_note: str | None  # why the chosen arm's targets do not cover the mark (None: they do)
    observation: dict[str, float]  # what it was made from: cx, cy, head_pitch, head_yaw
    # the feed-forward correction learnt from the arm's runs (ExecutionCorrection.summary; None: no runs)
    execution_correction: dict[str, Any] | None


def model_name(row: Model | Served, arm: str | None) -> str:
    """``gru #12 (left)`` for an arm's generator, ``svm #3`` for the hand selector."""
    return f"{row.kind} #{row.id}" + (f" ({arm})" if arm else "")


def stale_plan(session: Session, plan: dict[str, Any]) -> str | None:
    """Why a plan may not run because a model that made it no longer serves (None: both do)."""
    changed = []
    for what, arm in (("generator", as_arm(plan["arm"])), ("selector", None)):
        try:
            row: Model | None = serving_row(session, arm)
        except NoModel:
            row = None
        if row is None or row.id != plan[f"{what}_id"]:
            serving = "none" if row is None else model_name(row, arm)
            changed.append(f"{what} {plan[f'{what}_name']} made it, but {serving} serves now")
    if not changed:
        return None
    return f"plan {plan.get('id', '')} is stale: the " + " and the ".join(changed) + ": predict again"


def predict(
    session: Session, artifacts: ArtifactStore, observation: dict[str, float], joints: dict[str, Any]
) -> Prediction:
    """``observation`` {cx, cy, head_pitch, head_yaw}, ``joints`` {left, right: (5,)} → Prediction.

    FormatError for a bad observation or posture; ``server.serving.NoModel`` before training."""
    seen = validate_observation(observation, "observation")
    current = {arm: validate_joint_array(arm, [joints[arm]], f"{arm}_joints")[0] for arm in ARMS}
    row = np.array([[seen.cx, seen.cy, seen.head_pitch, seen.head_yaw]])
    recorded = serving_records(session)
    selector, selector_row = serving_selector(session, artifacts, recorded)
    label = int(selector.predict(row)[0])
    arm: Arm = ARMS[label]
    policy, generator_row = serving_policy(session, artifacts, arm, recorded)
    waypoints = policy.plan(row, current[arm][None], CameraModel())[0]
    correction = execution_correction(session, arm)
    if correction is not None:
        corrected, summary = correction.corrected(waypoints)[0], correction.summary(waypoints)
        waypoints = corrected
    safe, report = check_trajectory(arm, waypoints, policy.duration_s)
    calibration = generator_of(generator_row, artifacts)[1].calibration_id
    return Prediction(
        arm,
        safe,
        report.duration_s,
        report.as_dict(),
        generator_row.id,
        selector_row.id,
        model_name(generator_row, arm),
        model_name(selector_row, None),
        "the URDF" if calibration is None else f"calibration {calibration}",
        selector.uncovered(row, label),
        {"cx": seen.cx, "cy": seen.cy, "head_pitch": seen.head_pitch, "head_yaw": seen.head_yaw},
        None if correction is None else summary,
    )


def generated_trajectories(session: Session, artifacts: ArtifactStore, model: Model) -> list[LabelledDemo]:
    """What generator ``model`` makes for every camera sighting of its arm's targets, from the rest
    posture and after the safety filter, each with the target it was made for (for export);
    Conflict for a hand selector or an arm without targets."""
    if model.arm is None:
        raise Conflict(f"model {model.id} is a hand selector: it makes no trajectories")
    targets = session.scalars(select(Target).where(Target.arm == model.arm).order_by(Target.id)).all()
    sightings = [(t, o) for t in targets for o in t.observations]
    if not sightings:
        raise Conflict(f"the {model.arm} arm has no targets with camera observations to generate for")
    generator, meta = generator_of(model, artifacts)
    policy = policy_from_meta(generator, meta)
    rows = np.array([o.row for _, o in sightings])
    starts = np.tile(rest_posture(as_arm(model.arm)), (len(rows), 1))
    out = []
    for (target, seen), planned in zip(sightings, policy.plan(rows, starts, CameraModel()), strict=True):
        safe, report = check_trajectory(model.arm, planned, policy.duration_s)  # type: ignore[arg-type]
        rate = (len(safe) - 1) / report.duration_s
        labels = {"model_id": model.id, "target": target_label(target, [seen], artifacts)}
        notes = f"generated by model {model.id} ({model.kind}) for target {target.id}, observation {seen.id}"
        out.append((DemoRecord(model.arm, rate, safe, "grasp-cube", "generated", notes), labels))  # type: ignore[arg-type]
    return out
