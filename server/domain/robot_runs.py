"""Real-robot trials: a generated trajectory played on a robot, kept with where the hand ended
against the mark the mouth camera saw after the motion, so the Models page can put real trials
beside the simulated ones."""

from __future__ import annotations

import uuid
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.core.records import validate_joint_array
from server.domain.errors import Invalid
from server.domain.targets import hand_point, mark_on_bench
from server.learning.execution import ExecutionCorrection, end_direction, fit_execution_correction
from server.robot.kinematics import Arm, as_arm
from server.robot.vision import decode_image, detect_mark
from storage.artifacts import ArtifactStore
from storage.models import Model, RobotRun

SIGHTING = ("cx", "cy", "head_pitch", "head_yaw")


@dataclass
class RanPlan:
    """What the robot was sent and how it ended (the bridge's report)."""

    arm: Arm
    trajectory: list[list[float]]
    duration_s: float
    safety: dict[str, Any]
    generator_id: int | None
    selector_id: int | None
    outcome: str  # completed|stopped
    final_joints: list[float]
    head_pitch: float
    head_yaw: float
    robot: str = ""
    seen_before: dict[str, float] | None = None  # the observation the plan was made from
    condition: dict[str, Any] | None = None  # the robot as the run began (the bridge's condition)
    events: list[dict[str, Any]] = field(default_factory=list)  # what NAOqi raised during the motion


def record_run(session: Session, artifacts: ArtifactStore, ran: RanPlan, image: bytes | None, by: str) -> RobotRun:
    """Store one trial; the error is the hand's grasp point (FK of the joints read back) to the mark
    in ``image`` (None when no mark is seen), both through the robot model in use."""
    if ran.outcome not in ("completed", "stopped"):
        raise Invalid(f"outcome: {ran.outcome!r} is not completed or stopped")
    final = validate_joint_array(ran.arm, [ran.final_joints], "final_joints")[0]
    trajectory = validate_joint_array(ran.arm, ran.trajectory, "trajectory")
    for name in ("generator_id", "selector_id"):
        model_id = getattr(ran, name)
        if model_id is not None and session.get(Model, model_id) is None:
            raise Invalid(f"{name}: there is no model {model_id}")
    hand = hand_point(session, ran.arm, final)
    mark, detail, seen_after = None, "no picture after the motion", None
    if image is not None:
        try:
            found = detect_mark(decode_image(image))
        except ValueError as error:
            raise Invalid(f"image: {error}") from None
        detail = "" if found.found else f"the camera did not see the mark after the motion: {found.reason}"
        if found.found:
            mark = mark_on_bench(*found.centre(), ran.head_pitch, ran.head_yaw, session)
            seen_after = [*found.centre(), ran.head_pitch, ran.head_yaw]
    run = RobotRun(
        created_by=by,
        arm=ran.arm,
        robot=ran.robot[:128],
        generator_id=ran.generator_id,
        selector_id=ran.selector_id,
        trajectory=np.asarray(trajectory).tolist(),
        duration_s=float(ran.duration_s),
        safety=ran.safety,
        outcome=ran.outcome,
        final_joints=final.tolist(),
        hand_end=hand.round(5).tolist(),
        mark=None if mark is None else mark.round(5).tolist(),
        error_mm=None if mark is None else round(float(np.linalg.norm(hand - mark)) * 1000, 2),
        detail=detail,
        seen_before=None if ran.seen_before is None else [ran.seen_before[k] for k in SIGHTING],
        seen_after=None if seen_after is None else [float(v) for v in seen_after],
        condition=ran.condition,
        events=ran.events,
    )
    if image is not None:
        run.image = f"robot-runs/{uuid.uuid4().hex}.png"
        artifacts.write(run.image, image)
    session.add(run)
    session.commit()
    return run


# Per database and arm: the runs it was fitted from (count, newest id) and the fit; kept per arm,
# so predicts that alternate between the arms do not refit.
_CORRECTIONS: dict[tuple[str, str], tuple[tuple[int, int], ExecutionCorrection | None]] = {}


def execution_correction(session: Session, arm: str) -> ExecutionCorrection | None:
    """The arm's execution correction learnt from its completed runs (None before any), fitted
    again only when a run has been added or deleted since (predict asks on every call)."""
    completed = (RobotRun.arm == arm, RobotRun.outcome == "completed")
    count, newest = session.execute(select(func.count(RobotRun.id), func.max(RobotRun.id)).where(*completed)).one()
    if not count:
        return None
    where, runs = (str(session.get_bind().engine.url), arm), (count, newest)
    kept = _CORRECTIONS.get(where)
    if kept is None or kept[0] != runs:
        rows = session.execute(select(RobotRun.trajectory, RobotRun.final_joints).where(*completed)).all()
        sent = [np.asarray(trajectory, float) for trajectory, _ in rows]
        fitted = fit_execution_correction(
            as_arm(arm),
            np.array([t[-1] for t in sent]),
            np.array([final for _, final in rows], float),
            np.array([end_direction(t) for t in sent]),
        )
        kept = _CORRECTIONS[where] = (runs, fitted)
    return kept[1]


def runs_of(session: Session, generator_id: int | None = None) -> list[RobotRun]:
    query = select(RobotRun).order_by(RobotRun.id)
    if generator_id is not None:
        query = query.where(RobotRun.generator_id == generator_id)
    return list(session.scalars(query))
