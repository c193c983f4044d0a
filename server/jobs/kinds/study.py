"""Study: every configuration (method × arm × held-out fold × seed) trained and scored on its own,
here or on the Ray cluster at ``TEACHBENCH_RAY_ADDRESS`` (``server.evaluation.method_study``)."""

from __future__ import annotations

import json
from typing import Any, ClassVar

from pydantic import Field, model_validator
from sqlalchemy.orm import Session

from server.config import Settings
from server.core.files import atomic_write
from server.evaluation.executor import Where
from server.evaluation.method_study import run_study
from server.jobs.data import (
    EVALUATION_S,
    RECURRENT_ROWS_PER_S,
    TRIAL_S,
    JobProgress,
    Workspace,
    add_planner_calibration,
    arms_of,
    check_both_arms_taught,
    check_fold_count,
    planner_robot,
    simulated_truth,
)
from server.jobs.kind import JobKind, register
from server.jobs.kinds.train import generator_training_s
from server.jobs.params import Arm, LoopOrNone, Method, Source, TrainingParams
from server.jobs.snapshot import DataSnapshot
from server.robot import workbench as wb
from server.robot.kinematics import ARMS

CONFIGURATION_ROWS_PER_S = 0.8 * RECURRENT_ROWS_PER_S  # a configuration trains on one thread, not two


class StudyParams(TrainingParams):
    """Every configuration (method × arm × held-out fold × seed) trained and evaluated on its own."""

    title: ClassVar[str] = (
        "Study (every method × arm × held-out fold × seed, on the Ray cluster when the workers have one)"
    )
    methods: list[Method] = Field(
        default_factory=lambda: ["gru", "gmr", "promp"], min_length=1, description="The generator methods to compare."
    )
    arm: Arm = Field("both", description="left, right or both.")
    folds: int = Field(2, ge=1, le=99, description="How many of the rotating held-out folds.")
    seeds: int = Field(1, ge=1, le=100, description="Training seeds per configuration (seed, seed + 1, …).")
    source: Source = Field("augmented", description="augmented (transform model) or original (the demos only).")
    off_grid: LoopOrNone = 24

    @model_validator(mode="after")
    def _distinct_methods(self) -> StudyParams:
        if len(set(self.methods)) != len(self.methods):
            raise ValueError("methods: each method once")
        return self


def run_study_job(
    session: Session, work: Workspace, params: StudyParams, progress: JobProgress, data: DataSnapshot
) -> dict:
    """The study; its result, also in ``results.json``."""
    # The closed loop's hand selector learns from both arms, whichever arms the study trains.
    planner = planner_robot(data, params, progress)  # calibrates first when the targets changed
    robot = planner.robot
    datas = {arm: data.arm_data(arm, robot) for arm in (ARMS if params.off_grid >= 0 else arms_of(params))}
    total = len(params.methods) * len(arms_of(params)) * params.folds * params.seeds
    finished: list[dict] = []

    def on_row(row: dict) -> None:
        finished.append(row)
        what = f"{row['method']} {row['arm']} fold {row['fold']} seed {row['seed']}"
        outcome = (
            f"held-out median {row['held_out_median_mm']:.1f} mm" if row["status"] == "succeeded" else row["error"]
        )
        where_run = f" (Ray node {row['node'][:8]})" if "node" in row else ""
        progress(len(finished) / total, f"{len(finished)}/{total} {what}{where_run}: {outcome}", None)

    where = Where(ray_address=Settings().ray_address)
    progress(0.0, f"{total} configurations on {where}", None)
    result = run_study(datas, params, where, on_row, progress.check, simulated_truth())
    atomic_write(work.path / "results.json", json.dumps(result, indent=1).encode())
    made = add_planner_calibration(session, planner, [])
    return {**result, "report": work.relative, "calibration_ids": made, "robot_model": planner.why}


def check(params: StudyParams, targets_per_arm: dict[str, int]) -> None:
    if params.off_grid >= 0:
        check_both_arms_taught("off_grid", targets_per_arm, " (off_grid -1: no closed loop)")
    check_fold_count("folds", params.folds, arms_of(params), targets_per_arm)


def estimate(params: StudyParams) -> dict[str, Any]:
    per_configuration = EVALUATION_S + (len(wb.PLACEMENTS) + params.off_grid) * TRIAL_S * (params.off_grid >= 0)
    per_seed_fold_arm = sum(
        generator_training_s(params, method, CONFIGURATION_ROWS_PER_S) + per_configuration for method in params.methods
    )
    configurations = len(arms_of(params)) * params.folds * params.seeds
    return {"configurations, one after another": configurations * per_seed_fold_arm}


KIND = register(JobKind("study", StudyParams, run_study_job, estimate, check, position=3))
