"""Pipeline: template → augment → a generator per arm + the hand selector → evaluation, as one job."""

from __future__ import annotations

from typing import ClassVar

from pydantic import Field
from sqlalchemy.orm import Session

from server.jobs.data import JobProgress, Workspace, arms_of, planner_robot
from server.jobs.kind import JobKind, register
from server.jobs.kinds.evaluate import EvaluateParams, evaluate_into_report, evaluation_estimate
from server.jobs.kinds.train import TrainParams, generator_training_s, store_models, train_models
from server.jobs.params import Method, OffGrid, TrainingParams
from server.jobs.snapshot import DataSnapshot


class PipelineParams(TrainingParams):
    """Template → augment → a generator per arm + the SVM → evaluation, as one job."""

    title: ClassVar[str] = "Whole pipeline (template → augment → GRU per arm + SVM → evaluate)"
    model: Method = Field("gru", description="The generator method (the pipeline always trains the SVM as well).")
    off_grid: OffGrid = 48


def run_pipeline(
    session: Session, work: Workspace, params: PipelineParams, progress: JobProgress, data: DataSnapshot
) -> dict:
    """Template → augment → a generator per arm (the thesis's GRU unless ``model`` says another
    method) + SVM → evaluation, as one job."""
    train = TrainParams.model_validate(params.model_dump(exclude={"off_grid"}))
    planner = planner_robot(data, train, progress)  # calibrates first when the targets changed
    models = train_models(data, work, train, planner, progress, (0.0, 0.75))
    models += train_models(data, work, train.model_copy(update={"model": "svm"}), planner, progress, (0.75, 0.8))
    # Rows are added only after the evaluation: a write transaction held open during a long
    # computation would lock SQLite against the job's own progress updates.
    evaluation = EvaluateParams(off_grid=params.off_grid, seed=params.seed)
    result = evaluate_into_report(data, work, models, evaluation, progress, (0.8, 1.0))
    return {**store_models(session, planner, models), **result}


def estimate(params: PipelineParams) -> dict[str, float]:
    arms = len(arms_of(params))
    stages = {"training": arms * generator_training_s(params, params.model)}
    return stages | evaluation_estimate(arms, arms, True, params.refine, params.off_grid)


KIND = register(JobKind("pipeline", PipelineParams, run_pipeline, estimate, position=0))
