"""Train: a generator per arm (any registered method), or the hand selector."""

from __future__ import annotations

from typing import Annotated, Any, ClassVar

from pydantic import Field
from sqlalchemy.orm import Session

from server.evaluation.models import SELECTOR_FILE
from server.jobs.data import (
    ONE_PASS_S,
    RECURRENT_ROWS_PER_S,
    JobProgress,
    PlannerRobot,
    Workspace,
    add_planner_calibration,
    arms_of,
    check_both_arms_taught,
    check_fold_count,
    planner_robot,
    training_seconds,
)
from server.jobs.kind import JobKind, register
from server.jobs.params import Arm, OneOf, Source, TrainingParams
from server.jobs.snapshot import DataSnapshot
from server.learning.checkpoint import save_generator, save_hand_selector, state_fingerprint
from server.learning.generators import RECURRENT_KINDS
from server.learning.methods import METHODS
from server.learning.pipeline import train_arm_generators, train_selector
from server.learning.specs import GeneratorJob
from server.learning.training import EpochReport
from server.robot.kinematics import ARMS
from server.robot.robot_model import URDF_MODEL
from storage.models import Model


class TrainParams(TrainingParams):
    """A generator per arm, or the hand selector (``model`` svm: 10-fold CV over C and γ)."""

    title: ClassVar[str] = "Train"
    model: Annotated[str, OneOf((*METHODS, "svm"))] = Field(
        "gru", description="A generator method (gru: the thesis's one-to-many GRU) or svm (the hand selector)."
    )
    arm: Arm = Field("both", description="left, right or both.")
    source: Source = Field("augmented", description="augmented (transform model) or original (the demos only).")
    fold: int = Field(0, ge=0, le=99, description="Which rotating 10% of the targets to hold out for testing.")


def generator_file(arm: str, job: GeneratorJob) -> str:
    """The file name of an arm's generator, as jobs and ``teachbench train`` write it."""
    return f"{arm}-{job.kind}-{job.source}-{job.input_mode}.npz"


def train_models(
    data: DataSnapshot,
    work: Workspace,
    params: TrainParams,
    planner: PlannerRobot,
    progress: JobProgress,
    span=(0.0, 1.0),
) -> list[Model]:
    """The models ``params`` asks for, planning with ``planner``, their files in ``work`` and
    their rows not yet added."""
    lo, hi = span
    robot = planner.robot
    if params.model == "svm":
        both = [data.arm_data(arm, robot) for arm in ARMS]
        selector, selector_meta = train_selector(both, seed=params.seed, inputs=params.input_mode)  # type: ignore[arg-type]
        relative = f"{work.relative}/{SELECTOR_FILE}"
        sha = save_hand_selector(work.artifacts.path(relative), selector, selector_meta)
        new_views = (
            "" if selector.new_views_accuracy is None else f", {100 * selector.new_views_accuracy:.1f}% on new views"
        )
        progress(hi, f"hand selector: {100 * selector.best_accuracy:.1f}% 10-fold accuracy{new_views}", None)
        cv = {
            "cv_accuracy": selector.best_accuracy,
            "best_c": selector.best_c,
            "best_gamma": selector.best_gamma,
            "inputs": selector.inputs,
            "new_views_accuracy": selector.new_views_accuracy,
            "new_placements_accuracy": selector.new_placements_accuracy,
        }
        return [Model(kind="svm", arm=None, params=params.model_dump(), metrics=cv, artifact=relative, sha256=sha)]
    job, config = params.training_settings(params.model, params.fold)
    arms = arms_of(params)

    def before_each(i: int, arm: str) -> None:
        what = f"grasps synthesised every {job.synthesise_mm:g} mm, " if job.synthesise_mm else ""
        progress(lo + (hi - lo) * i / len(arms), f"{arm}: template and training set ({what}{job.rows:,} rows)", None)

    def on_epoch(arm: str, epoch: EpochReport) -> None:
        share = (arms.index(arm) + epoch.epoch / epoch.max_epochs) / len(arms)
        message = f"{arm} {job.kind}: epoch {epoch.epoch}, val {epoch.validation_loss:.4f}"
        progress(lo + (hi - lo) * share, message, epoch, series=f"{arm} {job.kind}")

    datas = {arm: data.arm_data(arm, robot) for arm in arms}
    trained = train_arm_generators(datas, job, config, on_epoch, progress.check, planner.calibration_id, before_each)
    made = []
    for arm, (generator, meta) in trained.items():
        relative = f"{work.relative}/{generator_file(arm, job)}"
        sha = save_generator(work.artifacts.path(relative), generator, meta)
        last = meta.history[-1]
        metrics: dict[str, Any] = {
            "epochs": len(meta.history),
            "one_pass": last.max_epochs == 1,  # fitted at once (MDC, GMR…): no epochs to count
            "validation_loss": last.validation_loss,
            "train_seconds": last.elapsed_s,
            "training_rows": meta.training_rows,
            "state_sha256": state_fingerprint(generator),  # equal exactly when the weights are
        }
        made.append(
            Model(kind=job.kind, arm=arm, params=params.model_dump(), artifact=relative, sha256=sha, metrics=metrics)
        )
    return made


def run_train(
    session: Session, work: Workspace, params: TrainParams, progress: JobProgress, data: DataSnapshot
) -> dict:
    planner = planner_for(data, params, progress)
    made = train_models(data, work, params, planner, progress)
    return store_models(session, planner, made)


def planner_for(data: DataSnapshot, params: TrainParams, progress: JobProgress) -> PlannerRobot:
    """What a train job plans with: a hand selector on pixel features plans with no robot model."""
    if params.model == "svm" and params.input_mode == "pixel":
        return PlannerRobot(URDF_MODEL, None, "")
    return planner_robot(data, params, progress)


def store_models(session: Session, planner: PlannerRobot, made: list[Model]) -> dict:
    """Add a job's models (and the calibration it fitted, first): its result's ids."""
    calibrations = add_planner_calibration(session, planner, [m for m in made if planner.why])
    session.add_all(made)
    session.flush()
    return {"model_ids": [m.id for m in made], "calibration_ids": calibrations, "robot_model": planner.why}


def check(params: TrainParams, targets_per_arm: dict[str, int]) -> None:
    if params.model == "svm":
        check_both_arms_taught("model", targets_per_arm)
    else:
        check_fold_count("fold", params.fold + 1, arms_of(params), targets_per_arm)


def generator_training_s(params: TrainingParams, model: str, rows_per_s: float = RECURRENT_ROWS_PER_S) -> float:
    """One arm's rough training seconds for a generator method."""
    return training_seconds(params, rows_per_s) if model in RECURRENT_KINDS else ONE_PASS_S


def estimate(params: TrainParams) -> dict[str, float]:
    if params.model == "svm":
        return {}
    return {"training": len(arms_of(params)) * generator_training_s(params, params.model)}


KIND = register(JobKind("train", TrainParams, run_train, estimate, check, position=1))
