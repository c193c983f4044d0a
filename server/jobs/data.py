"""What every job kind shares: the database's data as the learning library reads it, the job's
artefact directory, its progress reporter, the checks against the stored data and the rough costs.
"""

from __future__ import annotations

import hashlib
import shutil
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.config import Settings
from server.jobs.params import InvalidParams, TrainingParams
from server.jobs.snapshot import DataSnapshot
from server.learning.calibration import MIN_TARGETS_PER_ARM, ArmTargets, calibrate
from server.learning.dataset import target_folds
from server.learning.observability import observability
from server.learning.specs import GeneratorJob
from server.learning.training import EpochReport
from server.robot.camera import CameraModel
from server.robot.kinematics import ARMS
from server.robot.robot_model import URDF_MODEL, RobotModel, robot_errors
from storage.artifacts import ArtifactStore
from storage.models import Calibration, Target

# Rough costs on a 2-core machine like the one the bench ran on (``make bench``): the GRU trains
# at ~20,000 rows per second per epoch (batch 512, 2 threads); the one-pass methods take 10-50 s
# per arm; evaluating one generator ~25 s; one closed-loop trial ~0.3 s.
RECURRENT_ROWS_PER_S = 20_000
ONE_PASS_S = 45.0
EVALUATION_S = 25.0
TRIAL_S = 0.3


def training_seconds(params: TrainingParams, rows_per_s: float = RECURRENT_ROWS_PER_S) -> float:
    """One recurrent training's rough seconds, which ``max_minutes`` stops."""
    return min(params.rows * params.epochs / rows_per_s, 60 * params.max_minutes)


class JobProgress(Protocol):
    """Progress 0..1, a message and (for training) an epoch's metrics; ``check`` raises on cancel."""

    def __call__(self, fraction: float, message: str, epoch: EpochReport | None, series: str = "") -> None:
        """``series`` names the curve an epoch belongs to (one per trained model)."""

    def check(self) -> None: ...


class Workspace:
    """A job's artefact directory: kept when the job succeeds, removed otherwise. ``relative`` must
    already be recorded on the job's row, so a worker killed right after the directory appears
    still leaves a name to clean up."""

    def __init__(self, artifacts: ArtifactStore, relative: str) -> None:
        self.artifacts, self.relative = artifacts, relative
        self.path = artifacts.path(relative)
        self.path.mkdir(parents=True, exist_ok=True)

    def discard(self) -> None:
        shutil.rmtree(self.path, ignore_errors=True)


def arms_of(params: Any) -> tuple[str, ...]:
    """The arms a job's ``arm`` names (``both``, or no ``arm`` at all: both)."""
    arm = getattr(params, "arm", "both")
    return ARMS if arm == "both" else (arm,)


def targets_per_arm(session: Session) -> dict[str, int]:
    """How many usable targets each arm has (what the data checks look at)."""
    counts: dict[str, int] = {}
    for arm in ARMS:
        query = select(func.count(Target.id)).where(Target.arm == arm, Target.observations.any())
        counts[arm] = session.scalar(query) or 0
    return counts


@dataclass(frozen=True)
class CalibrationInputs:
    """What a calibration is fitted from now: each arm with enough usable targets, those left out
    and why, and a fingerprint of all of it (equal exactly when the targets and their observations
    are)."""

    sets: list[ArmTargets]
    skipped: list[str]
    fingerprint: str
    runs: list[ArmTargets]  # per arm, the robot runs whose mark was seen before and after the motion

    @property
    def target_count(self) -> int:
        return sum(len(s.joints) for s in self.sets)


def calibration_inputs(data: DataSnapshot) -> CalibrationInputs:
    """The usable targets of each arm as calibration reads them (an arm with fewer than the
    minimum is left out, and said so)."""
    sets, skipped, digest = [], [], hashlib.sha256()
    for arm in ARMS:
        targets = data.usable_targets(arm)
        for target in targets:
            digest.update(f"{arm}:{target['id']}:".encode())
            digest.update(np.asarray(np.asarray(target["joints"], np.float32), np.float64).tobytes())
            digest.update(np.asarray(target["observations"], np.float64).tobytes())
        if len(targets) < MIN_TARGETS_PER_ARM:
            skipped.append(f"{arm} arm: {len(targets)} targets with observations")
            continue
        sets.append(
            ArmTargets(
                arm,
                np.stack([np.asarray(np.asarray(t["joints"], np.float32), float) for t in targets]),
                np.array([r for t in targets for r in t["observations"]], float),
                np.concatenate([np.full(len(t["observations"]), k) for k, t in enumerate(targets)]),
                tuple(t["id"] for t in targets),
            )
        )
    runs = []
    for arm in ARMS:
        seen = data.runs(arm)
        for run in seen:
            digest.update(f"run {arm}:{run['id']}:".encode())
            rows = [run["final_joints"], run["seen_before"] or [], run["seen_after"] or []]
            digest.update(np.concatenate([np.asarray(r, np.float64) for r in rows]).tobytes())
        if seen:
            runs.append(
                ArmTargets(
                    arm,
                    np.array([r["final_joints"] for r in seen], float),
                    np.array([row for r in seen for row in (r["seen_before"], r["seen_after"])], float),
                    np.repeat(np.arange(len(seen)), 2),
                    tuple(r["id"] for r in seen),
                    hand_weight=0.0,
                )
            )
    return CalibrationInputs(sets, skipped, digest.hexdigest(), runs)


def fit_calibration(inputs: CalibrationInputs, leave_one_out: bool = True) -> Calibration:
    """A new (not yet added) Calibration row fitted to ``inputs``, which must have an arm."""
    result = calibrate(inputs.sets, leave_one_out=leave_one_out, runs=inputs.runs)
    seen = observability(inputs.sets, CameraModel(), result.free, result.robot, result.marks)
    return Calibration(
        deviations=result.robot.as_dict(),
        summary={**result.summary(), "observability": seen, "skipped": inputs.skipped},
        target_ids=[i for s in inputs.sets for i in s.ids],
        inputs_sha256=inputs.fingerprint,
    )


def calibration_name(row: Calibration) -> str:
    """How a model's page names the robot model it plans with: ``calibration 3 (24 targets)``."""
    return f"calibration {row.id} ({len(row.target_ids)} targets)"


@dataclass
class PlannerRobot:
    """The robot model a training plans with, the calibration row it comes from (None: the URDF;
    a row without an id: fitted by this job, to be added with its models) and why, in words."""

    robot: RobotModel
    calibration: Calibration | None
    why: str

    @property
    def calibration_id(self) -> int | None:
        return None if self.calibration is None else self.calibration.id


def planner_robot(data: DataSnapshot, params: TrainingParams, progress: JobProgress | None = None) -> PlannerRobot:
    """The robot model training plans with. ``robot_model`` urdf: the URDF. calibrated: the newest
    calibration when it was fitted from the targets and observations there are now; else a
    calibration fitted here (when an arm has enough targets); else the newest one, though the
    targets changed since; the URDF only when there is no calibration and none can be fitted."""
    if params.robot_model == "urdf":
        return PlannerRobot(URDF_MODEL, None, "the URDF (robot_model urdf)")
    newest = None if data.calibration is None else Calibration(**data.calibration)  # as it was, not added
    inputs = calibration_inputs(data)
    if newest is not None and newest.inputs_sha256 == inputs.fingerprint:
        return PlannerRobot(RobotModel.from_dict(newest.deviations), newest, calibration_name(newest))
    if inputs.sets:
        since = "there was none" if newest is None else f"the targets changed since calibration {newest.id}"
        if progress is not None:
            progress.check()
            progress(0.0, f"calibrating from {inputs.target_count} targets first ({since})", None)
        row = fit_calibration(inputs)
        after = ", ".join(f"{arm} {v['after']['median_mm']:.2f} mm" for arm, v in row.summary["arms"].items())
        why = f"calibrated by this job from {inputs.target_count} targets ({since}; hand to mark {after})"
        return PlannerRobot(RobotModel.from_dict(row.deviations), row, why)
    impossible = "; ".join(inputs.skipped)
    if newest is not None:
        why = f"{calibration_name(newest)}, though the targets changed since and cannot refit it ({impossible})"
        return PlannerRobot(RobotModel.from_dict(newest.deviations), newest, why)
    need = f"at least {MIN_TARGETS_PER_ARM} targets with observations on an arm"
    return PlannerRobot(URDF_MODEL, None, f"the URDF: calibration impossible ({impossible}; it needs {need})")


def add_planner_calibration(session: Session, planner: PlannerRobot, models: list[Any]) -> list[int]:
    """Add the calibration a job fitted (if it did), and name the robot model on its models'
    metrics; the ids of calibrations this job made (for its result)."""
    made: list[int] = []
    if planner.calibration is not None and planner.calibration.id is None:
        session.add(planner.calibration)
        session.flush()
        made.append(planner.calibration.id)
        planner.why = planner.why.replace("calibrated by this job", f"calibration {planner.calibration.id}", 1)
    for model in models:
        model.metrics = {**model.metrics, "calibration_id": planner.calibration_id, "robot_model": planner.why}
    return made


def newest_calibration(session: Session) -> Calibration | None:
    return session.scalars(select(Calibration).order_by(Calibration.id.desc()).limit(1)).first()


def newest_robot_model(session: Session) -> tuple[RobotModel, int | None]:
    """The newest calibration's robot model and its id; the URDF (None) while there is none."""
    newest = newest_calibration(session)
    if newest is None:
        return URDF_MODEL, None
    return RobotModel.from_dict(newest.deviations), newest.id


def simulated_truth() -> RobotModel:
    """The simulated robot evaluations run on (TEACHBENCH_ROBOT_ERRORS)."""
    return robot_errors(Settings().robot_errors)


def check_both_arms_taught(key: str, targets_per_arm: dict[str, int], why: str = "") -> None:
    """InvalidParams when an arm has no usable targets: the hand selector learns from both arms."""
    missing = [arm for arm in ARMS if not targets_per_arm.get(arm)]
    if missing:
        raise InvalidParams(
            f"params.{key}: the hand selector learns from both arms, and the {missing[0]} arm has no "
            f"targets with observations{why}"
        )


def check_fold_count(key: str, wanted: int, arms: tuple[str, ...], targets_per_arm: dict[str, int]) -> None:
    """InvalidParams when an arm's usable targets make fewer than ``wanted`` held-out folds (the
    rotating 10 % that ``GeneratorJob.test_fraction`` holds out)."""
    for arm in arms:
        targets = targets_per_arm.get(arm, 0)
        available = len(target_folds(targets, GeneratorJob.test_fraction, np.random.default_rng(0)))
        if wanted > available:
            asked = f"fold {wanted - 1}" if key == "fold" else f"{wanted} folds"
            raise InvalidParams(
                f"params.{key}: the {arm} arm's {targets} targets make {available} held-out folds "
                f"(0–{available - 1}), not {asked}"
            )
