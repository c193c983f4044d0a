"""Calibrate: the robot's deviations from its URDF fitted to every usable taught target."""

from __future__ import annotations

import json
from typing import ClassVar

from pydantic import Field
from sqlalchemy.orm import Session

from server.core.files import atomic_write
from server.jobs.data import JobProgress, Workspace, calibration_inputs, fit_calibration
from server.jobs.kind import JobKind, register
from server.jobs.params import InvalidParams, JobParams
from server.jobs.snapshot import DataSnapshot
from server.learning.calibration import MIN_TARGETS_PER_ARM, CalibrationError
from server.robot.kinematics import ARMS

CALIBRATION_S = 5.0  # one fit to both arms' targets on the bench's 2-core machine


class CalibrateParams(JobParams):
    """The robot's joint offsets, link lengths and camera mount fitted from the taught targets."""

    title: ClassVar[str] = "Calibrate the robot from its taught targets"
    leave_one_out: bool = Field(True, description="Also refit without each target in turn (its honest residual).")


def run_calibrate(
    session: Session, work: Workspace, params: CalibrateParams, progress: JobProgress, data: DataSnapshot
) -> dict:
    """Fit the robot's deviations from every usable target of both arms (an arm with fewer than
    the minimum is left out and said so); the result is stored as a new Calibration."""
    inputs = calibration_inputs(data)
    if not inputs.sets:
        raise CalibrationError(
            f"calibration needs at least {MIN_TARGETS_PER_ARM} targets with observations on an arm: "
            + "; ".join(inputs.skipped)
        )
    left_out = f" ({'; '.join(inputs.skipped)}: left out)" if inputs.skipped else ""
    progress(0.05, f"fitting {inputs.target_count} targets{left_out}", None)
    progress.check()
    row = fit_calibration(inputs, leave_one_out=params.leave_one_out)
    atomic_write(work.path / "calibration.json", json.dumps(row.summary, indent=1).encode())
    after = ", ".join(f"{arm} {v['after']['median_mm']:.2f} mm" for arm, v in row.summary["arms"].items())
    progress(1.0, f"hand-to-mark median {after}; {len(row.summary['held'])} parameters held", None)
    # The row last: a write held open across progress reports would lock SQLite against them.
    session.add(row)
    session.flush()
    return {"calibration_ids": [row.id], "report": work.relative}


def check(params: CalibrateParams, targets_per_arm: dict[str, int]) -> None:
    if max(targets_per_arm.values(), default=0) < MIN_TARGETS_PER_ARM:
        have = ", ".join(f"{arm} {targets_per_arm.get(arm, 0)}" for arm in ARMS)
        raise InvalidParams(
            f"calibrate: needs at least {MIN_TARGETS_PER_ARM} targets with observations on an arm ({have})"
        )


def estimate(params: CalibrateParams) -> dict[str, float]:
    return {"calibration": CALIBRATION_S * (12 if params.leave_one_out else 1)}


KIND = register(JobKind("calibrate", CalibrateParams, run_calibrate, estimate, check, form="targets", position=5))
