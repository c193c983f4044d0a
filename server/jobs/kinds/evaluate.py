"""Evaluate: models together into one report (held-out errors, robustness, smoothness, limits,
comparisons, the hand selector and the simulated closed loop); started from the Models page."""

from __future__ import annotations

from typing import Annotated, ClassVar

from pydantic import Field
from sqlalchemy.orm import Session

from server.evaluation.models import evaluate_models
from server.evaluation.report import write_report
from server.jobs.data import EVALUATION_S, TRIAL_S, JobProgress, Workspace, simulated_truth
from server.jobs.kind import JobKind, register
from server.jobs.params import MAX_MODEL_IDS, JobParams, OffGrid, Seed
from server.jobs.snapshot import DataSnapshot
from server.learning.checkpoint import load_generator, load_hand_selector
from server.robot import workbench as wb
from server.robot.kinematics import ARMS
from storage.models import MAX_ID, Model

ModelId = Annotated[int, Field(gt=0, le=MAX_ID)]  # an id every database can hold


class EvaluateParams(JobParams):
    """Held-out errors, robustness, smoothness, limits, comparisons and the simulated closed loop."""

    title: ClassVar[str] = "Evaluate"
    model_ids: list[ModelId] = Field(
        default_factory=list, max_length=MAX_MODEL_IDS, description="The models to evaluate together."
    )
    off_grid: OffGrid = 24
    closed_loop: bool = Field(True, description="Run the closed loop in simulation (needs the SVM).")
    seed: Seed = 0


def evaluate_into_report(
    data: DataSnapshot,
    work: Workspace,
    models: list[Model],
    params: EvaluateParams,
    progress: JobProgress,
    span: tuple[float, float] = (0.0, 1.0),
) -> dict:
    """Evaluate ``models`` together (generators on held-out grasps, SVM, closed loop) into one
    report, read from their artefacts; each report entry is named by its model's artefact path
    (unique, unlike file names: two jobs both write ``left-gru-augmented-bench.npz``). The models'
    metrics gain what the report measured of them."""
    generators = [(m.artifact, *load_generator(work.artifacts.path(m.artifact))) for m in models if m.arm]
    selectors = [load_hand_selector(work.artifacts.path(m.artifact))[0] for m in models if m.arm is None]
    arms = sorted({m.arm for m in models if m.arm} or set(ARMS))
    datas = {arm: data.arm_data(arm) for arm in arms}
    lo, hi = span

    def step(done: int, total: int) -> None:
        progress(lo + (hi - lo) * done / total, f"evaluating: step {done} of {total}", None)

    result = evaluate_models(
        generators,
        selectors[-1] if selectors else None,
        datas,
        params.closed_loop,
        params.off_grid,
        params.seed,
        step,
        simulated_truth(),
    )
    write_report(result, work.path)
    summary = result.as_dict()
    for m in models:
        m.report = work.relative
        mine = [x for x in summary["models"] if x["name"] == m.artifact]
        if mine:
            m.metrics = {
                **m.metrics,
                "end_effector_mm": {k: v for k, v in mine[0]["end_effector_mm"].items() if k != "histogram"},
            }
        loop = mine[0]["closed_loop"] if mine else None
        if loop:  # this generator's own loop, and the generator alone where it refines
            m.metrics = {**m.metrics, "closed_loop": loop["as_trained"], "closed_loop_alone": loop["generator_alone"]}
        elif m.arm is None and summary["closed_loop"]:  # the hand selector: every trial chose an arm
            m.metrics = {**m.metrics, "closed_loop": summary["closed_loop"]["rates"]}
    return {"report": work.relative}


def run_evaluate(
    session: Session, work: Workspace, params: EvaluateParams, progress: JobProgress, data: DataSnapshot
) -> dict:
    models = [session.get(Model, i) for i in params.model_ids]
    missing = [i for i, m in zip(params.model_ids, models, strict=True) if m is None]
    if missing or not models:
        raise ValueError(f"params.model_ids: unknown models {missing}" if missing else "params.model_ids: empty")
    return evaluate_into_report(data, work, models, params, progress)  # type: ignore[arg-type]


def evaluation_estimate(generators: int, arms: int, closed_loop: bool, refines: bool, off_grid: int) -> dict:
    """Rough seconds of ``evaluate_models``: each generator's held-out grasps, then one loop for
    an arm's first generator, one more per further generator, each again without refinement where
    it refines."""
    stages = {"evaluation": generators * EVALUATION_S}
    if closed_loop:
        loops = (1 + max(0, generators - arms)) * (2 if refines else 1)
        stages["closed loop"] = loops * (len(wb.PLACEMENTS) + off_grid) * TRIAL_S
    return stages


def estimate(params: EvaluateParams) -> dict[str, float]:
    return evaluation_estimate(len(params.model_ids), len(ARMS), params.closed_loop, False, params.off_grid)


KIND = register(JobKind("evaluate", EvaluateParams, run_evaluate, estimate, form="models", position=6))
