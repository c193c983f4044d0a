"""Curve: data efficiency, each method's error and closed loop after teaching 2, 3, 4, … targets
per arm, chosen by each strategy (``server.evaluation.curve``); both arms, the pool being every
stored target."""

from __future__ import annotations

import json
from typing import Annotated, ClassVar

from pydantic import Field, model_validator
from sqlalchemy.orm import Session

from server.config import Settings
from server.core.files import atomic_write
from server.evaluation.curve import COUNTS, STRATEGIES, run_curve_study
from server.evaluation.executor import Where
from server.jobs.data import (
    EVALUATION_S,
    TRIAL_S,
    JobProgress,
    Workspace,
    add_planner_calibration,
    planner_robot,
    simulated_truth,
)
from server.jobs.kind import JobKind, register
from server.jobs.kinds.train import generator_training_s
from server.jobs.params import InvalidParams, LoopOrNone, Method, OneOf, Source, TrainingParams
from server.jobs.snapshot import DataSnapshot
from server.learning.dataset import ArmData
from server.robot import workbench as wb
from server.robot.kinematics import ARMS

Strategy = Annotated[str, OneOf(STRATEGIES)]
TargetCount = Annotated[int, Field(ge=2, le=100)]


class CurveParams(TrainingParams):
    """Each method after teaching `counts` targets per arm, chosen by each of `strategies`."""

    title: ClassVar[str] = "Data-efficiency curve (error and closed loop against the targets taught)"
    methods: list[Method] = Field(
        default_factory=lambda: ["gru", "gmr", "promp"],
        min_length=1,
        description="The generator methods to draw curves of.",
    )
    source: Source = Field("augmented", description="augmented (transform model) or original (the demos only).")
    off_grid: LoopOrNone = 24
    strategies: list[Strategy] = Field(
        default_factory=lambda: list(STRATEGIES), min_length=1, description="How the curve chooses where to teach."
    )
    counts: list[TargetCount] = Field(
        default_factory=lambda: list(COUNTS), min_length=1, description="Targets taught per arm at each curve point."
    )
    draws: int = Field(10, ge=1, le=100, description="Random orders of teaching the curve draws.")

    @model_validator(mode="after")
    def _distinct(self) -> CurveParams:
        for name in ("methods", "strategies", "counts"):
            if len(set(getattr(self, name))) != len(getattr(self, name)):
                raise ValueError(f"{name}: each once")
        return self

    @property
    def chains(self) -> int:
        return sum(self.draws if s == "random" else 1 for s in self.strategies)


def run_curve_job(
    session: Session, work: Workspace, params: CurveParams, progress: JobProgress, data: DataSnapshot
) -> dict:
    """The curve; its result, also in ``results.json``."""
    planner = planner_robot(data, params, progress)  # calibrates first when the targets changed
    robot = planner.robot
    datas: dict[str, ArmData] = {arm: data.arm_data(arm, robot) for arm in ARMS}
    expected = len(params.methods) * params.chains * len(params.counts)
    points: list[dict] = []

    def on_point(point: dict) -> None:
        points.append(point)
        arms = ", ".join(
            f"{arm} loop {sum(a.get('loop', []))}/{len(a.get('loop', []))}" for arm, a in point["arms"].items()
        )
        what = f"{point['method']} {point['strategy']} draw {point['draw']}, {point['count']} per arm"
        progress(len(points) / expected, f"{what}: {arms}", None)

    where = Where(ray_address=Settings().ray_address)
    progress(0.0, f"{params.chains} teaching orders per method on {where}", None)
    result = run_curve_study(datas, params, simulated_truth(), where, on_point, progress.check)
    atomic_write(work.path / "results.json", json.dumps(result, indent=1).encode())
    made = add_planner_calibration(session, planner, [])
    return {**result, "report": work.relative, "calibration_ids": made, "robot_model": planner.why}


def check(params: CurveParams, targets_per_arm: dict[str, int]) -> None:
    fewest = min(ARMS, key=lambda arm: targets_per_arm.get(arm, 0))
    if targets_per_arm.get(fewest, 0) < 2:
        raise InvalidParams(
            f"params.counts: a curve teaches both arms, from 2 targets each; the {fewest} arm has "
            f"{targets_per_arm.get(fewest, 0)} with observations"
        )


def estimate(params: CurveParams) -> dict[str, float]:
    """Rough: at each point both arms train and are scored twice (alone and served) over the bench,
    then one closed loop."""
    loop = (len(wb.PLACEMENTS) + params.off_grid) * TRIAL_S if params.off_grid >= 0 else 0.0
    per_point = sum(len(ARMS) * (generator_training_s(params, m) + 2 * EVALUATION_S) + loop for m in params.methods)
    return {"curve points, one after another": params.chains * len(params.counts) * per_point}


KIND = register(JobKind("curve", CurveParams, run_curve_job, estimate, check, position=4))
