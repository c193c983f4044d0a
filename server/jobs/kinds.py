"""What each job kind does: the learning library's functions on the database's data.

Every kind writes its files into a fresh artefact directory and adds its rows in one final
transaction; a failure or a cancel removes the directory, so nothing half-written remains.
"""

from __future__ import annotations

import io
import json
import shutil
from collections.abc import Callable
from typing import Any, Protocol

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.config import Settings
from server.core.files import atomic_write
from server.jobs.params import (
    AugmentParams,
    CalibrateParams,
    EvaluateParams,
    InvalidParams,
    JobParams,
    PipelineParams,
    StudyParams,
    TrainingParams,
    TrainParams,
)
from server.jobs.study import Configuration, executor_name, run_curve_study, run_study
from server.learning.calibration import MIN_TARGETS_PER_ARM, ArmTargets, CalibrationError, calibrate
from server.learning.checkpoint import (
    load_generator,
    load_hand_selector,
    save_generator,
    save_hand_selector,
    state_fingerprint,
)
from server.learning.dataset import ArmData, arm_data_from_records, target_folds, training_set
from server.learning.generators import RECURRENT_KINDS
from server.learning.pipeline import train_arm_generator, train_selector
from server.learning.report import write_report
from server.learning.specs import GeneratorJob
from server.learning.study import SELECTOR_FILE, evaluate_models
from server.learning.template import average_template
from server.learning.train import EpochReport
from server.robot.kinematics import ARMS
from server.robot.robot_model import URDF_MODEL, RobotModel, robot_errors
from storage.artifacts import ArtifactStore
from storage.models import Calibration, Dataset, Demo, Model, Target

# Rough costs on a 2-core machine like the one the bench ran on (``make bench``): the GRU trains
# at ~20,000 rows per second per epoch (batch 512, 2 threads); the one-pass methods take 10-50 s
# per arm; evaluating one generator ~25 s; one closed-loop trial ~0.3 s.
RECURRENT_ROWS_PER_S = 20_000
ONE_PASS_S = 45.0
CALIBRATION_S = 5.0  # one fit to both arms' targets
EVALUATION_S = 25.0
TRIAL_S = 0.3


def estimate_seconds(params: JobParams) -> dict[str, float]:
    """A validated job's rough duration on this kind of machine, by stage, and in total."""
    arms = len(_arms(params))
    stages: dict[str, float] = {}

    def training_s(p: TrainingParams, rows_per_s: float) -> float:  # one recurrent training, which max_minutes stops
        return min(p.rows * p.epochs / rows_per_s, 60 * p.max_minutes)

    if isinstance(params, StudyParams):
        recurrent = sum(k in RECURRENT_KINDS for k in params.methods)
        per_seed_fold_arm = recurrent * training_s(params, 0.8 * RECURRENT_ROWS_PER_S)
        per_seed_fold_arm += (len(params.methods) - recurrent) * ONE_PASS_S + len(params.methods) * EVALUATION_S
        if params.off_grid >= 0:
            per_seed_fold_arm += len(params.methods) * (24 + params.off_grid) * TRIAL_S
        stages["configurations, one after another"] = arms * params.folds * params.seeds * per_seed_fold_arm
    if isinstance(params, TrainParams | PipelineParams) and params.model != "svm":
        recurrent = params.model in RECURRENT_KINDS
        stages["training"] = arms * (training_s(params, RECURRENT_ROWS_PER_S) if recurrent else ONE_PASS_S)
    if isinstance(params, AugmentParams):
        stages["augmentation"] = arms * params.rows / 500_000
    if isinstance(params, CalibrateParams):
        stages["calibration"] = CALIBRATION_S * (12 if params.leave_one_out else 1)
    if isinstance(params, EvaluateParams | PipelineParams):
        generators = len(params.model_ids) if isinstance(params, EvaluateParams) else arms
        stages["evaluation"] = generators * EVALUATION_S
        if not isinstance(params, EvaluateParams) or params.closed_loop:
            # One loop for an arm's first generator, one more per further generator, each again
            # without refinement where it refines (server.learning.study.evaluate_models).
            refine = isinstance(params, PipelineParams) and params.refine
            loops = (1 + max(0, generators - arms)) * (2 if refine else 1)
            stages["closed loop"] = loops * (24 + params.off_grid) * TRIAL_S
    return {**stages, "total": sum(stages.values())}


class JobProgress(Protocol):
    """Progress 0..1, a message and (for training) an epoch's metrics; ``check`` raises on cancel."""

    def __call__(self, fraction: float, message: str, epoch: EpochReport | None, series: str = "") -> None:
        """``series`` names the curve an epoch belongs to (one per trained model)."""

    def check(self) -> None: ...


def _usable_targets(session: Session, arm: str) -> list[Target]:
    """The arm's targets that learning uses: those with at least one observation, by id."""
    return [t for t in session.scalars(select(Target).where(Target.arm == arm).order_by(Target.id)) if t.observations]


def arm_target_ids(session: Session, arm: str) -> list[int]:
    """The database ids of ``arm_data_from_db``'s targets, by their index there."""
    return [t.id for t in _usable_targets(session, arm)]


def arm_data_from_db(session: Session, arm: str, robot: RobotModel = URDF_MODEL) -> ArmData:
    """One arm's usable data: demos not rejected, targets with at least one observation; ``robot``
    the planner's model of the robot."""
    demos = session.scalars(select(Demo).where(Demo.arm == arm, Demo.status != "rejected").order_by(Demo.id))
    targets = _usable_targets(session, arm)
    return arm_data_from_records(
        arm,  # type: ignore[arg-type]
        [(d.used, d.rate_hz) for d in demos],
        [(t.array, _observation_rows(t)) for t in targets],
        robot=robot,
    )


def _observation_rows(target: Target) -> list[list[float]]:
    return [[o.cx, o.cy, o.head_pitch, o.head_yaw] for o in target.observations]


def planner_robot(session: Session, params: TrainingParams) -> tuple[RobotModel, int | None]:
    """The robot model training plans with and the calibration it comes from: the newest
    calibration with ``robot_model`` calibrated (the URDF while there is none), else the URDF."""
    return (URDF_MODEL, None) if params.robot_model == "urdf" else newest_robot_model(session)


def newest_robot_model(session: Session) -> tuple[RobotModel, int | None]:
    """The newest calibration's robot model and its id; the URDF (None) while there is none."""
    newest = session.scalars(select(Calibration).order_by(Calibration.id.desc()).limit(1)).first()
    if newest is None:
        return URDF_MODEL, None
    return RobotModel.from_dict(newest.deviations), newest.id


def simulated_truth() -> RobotModel:
    """The simulated robot evaluations run on (TEACHBENCH_ROBOT_ERRORS)."""
    return robot_errors(Settings().robot_errors)


def run_calibrate(session: Session, work: Workspace, params: CalibrateParams, progress: JobProgress) -> dict:
    """Fit the robot's deviations from every usable target of both arms (an arm with fewer than
    the minimum is left out and said so); the result is stored as a new Calibration."""
    sets, skipped = [], []
    for arm in ARMS:
        targets = _usable_targets(session, arm)
        if len(targets) < MIN_TARGETS_PER_ARM:
            skipped.append(f"{arm} arm: {len(targets)} targets with observations")
            continue
        rows = [_observation_rows(t) for t in targets]
        sets.append(
            ArmTargets(
                arm,
                np.stack([np.asarray(t.array, float) for t in targets]),
                np.array([r for obs in rows for r in obs], float),
                np.concatenate([np.full(len(obs), k) for k, obs in enumerate(rows)]),
                tuple(t.id for t in targets),
            )
        )
    if not sets:
        raise CalibrationError(
            f"calibration needs at least {MIN_TARGETS_PER_ARM} targets with observations on an arm: "
            + "; ".join(skipped)
        )
    left_out = f" ({'; '.join(skipped)}: left out)" if skipped else ""
    progress(0.05, f"fitting {sum(len(s.joints) for s in sets)} targets{left_out}", None)
    progress.check()
    result = calibrate(sets, leave_one_out=params.leave_one_out)
    summary = {**result.summary(), "skipped": skipped}
    atomic_write(work.path / "calibration.json", json.dumps(summary, indent=1).encode())
    after = ", ".join(f"{arm} {v['after']['median_mm']:.2f} mm" for arm, v in summary["arms"].items())
    progress(1.0, f"hand-to-mark median {after}; {len(summary['held'])} parameters held", None)
    # The row last: a write held open across progress reports would lock SQLite against them.
    ids = [i for s in sets for i in s.ids]
    row = Calibration(deviations=result.robot.as_dict(), summary=summary, target_ids=ids)
    session.add(row)
    session.flush()
    return {"calibration_ids": [row.id], "report": work.relative}


def _arms(params: JobParams) -> tuple[str, ...]:
    arm = getattr(params, "arm", "both")
    return ARMS if arm == "both" else (arm,)


def check_against_data(session: Session, params: JobParams) -> None:
    """InvalidParams, when the job is submitted rather than minutes later in a worker, for what the
    stored data cannot give: a held-out fold (a train job's ``fold``, a study's ``folds``) that the
    arm's targets do not make, or a hand selector without both arms' targets."""
    counts: dict[str, int] = {}
    for arm in ARMS:
        query = select(func.count(Target.id)).where(Target.arm == arm, Target.observations.any())
        counts[arm] = session.scalar(query) or 0
    check_folds(params, counts)


def check_folds(params: JobParams, targets_per_arm: dict[str, int]) -> None:
    """InvalidParams for a held-out fold (a train job's ``fold``, a study's ``folds``) that an
    arm's usable targets (their number per arm) do not make, or for a hand selector (``model``
    svm, a study's closed loop) when an arm has none: it learns from both arms; for a calibration
    without enough targets on any arm."""
    if isinstance(params, CalibrateParams):
        if max(targets_per_arm.values(), default=0) < MIN_TARGETS_PER_ARM:
            have = ", ".join(f"{arm} {targets_per_arm.get(arm, 0)}" for arm in ARMS)
            raise InvalidParams(
                f"calibrate: needs at least {MIN_TARGETS_PER_ARM} targets with observations on an arm ({have})"
            )
        return
    selector = (isinstance(params, TrainParams) and params.model == "svm") or (
        isinstance(params, StudyParams) and params.off_grid >= 0
    )
    missing = [arm for arm in ARMS if selector and not targets_per_arm.get(arm)]
    if missing:
        key = "off_grid" if isinstance(params, StudyParams) else "model"
        raise InvalidParams(
            f"params.{key}: the hand selector learns from both arms, and the {missing[0]} arm has no "
            f"targets with observations" + (" (off_grid -1: no closed loop)" if key == "off_grid" else "")
        )
    if isinstance(params, TrainParams) and params.model != "svm":
        key, wanted = "fold", params.fold + 1
    elif isinstance(params, StudyParams):
        key, wanted = "folds", params.folds
    else:
        return
    for arm in _arms(params):
        targets = targets_per_arm[arm]
        available = len(target_folds(targets, GeneratorJob.test_fraction, np.random.default_rng(0)))
        if wanted > available:
            asked = f"fold {wanted - 1}" if key == "fold" else f"{wanted} folds"
            raise InvalidParams(
                f"params.{key}: the {arm} arm's {targets} targets make {available} held-out folds "
                f"(0–{available - 1}), not {asked}"
            )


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


def augmented_npz(data: ArmData, params: AugmentParams) -> tuple[int, bytes]:
    """One arm's augmented training set as an augment job and ``teachbench augment`` write it: the
    number of rows and an ``.npz`` of inputs ``(N,F)``, trajectories ``(N,T,5)``, target_index
    ``(N,)`` and the template ``(T,5)``."""
    template = average_template(data.demos, data.rates_hz, method=params.template)  # type: ignore[arg-type]
    rows = training_set(
        data,
        template.mean,
        params.input_mode,  # type: ignore[arg-type]  # one of INPUT_MODES: the field checks it
        "augmented",
        np.array([], int),
        -(-params.rows // len(data.observations)),
        np.random.default_rng(params.seed),
    )
    buffer = io.BytesIO()
    np.savez(
        buffer,
        inputs=rows.inputs,
        trajectories=rows.trajectories,
        target_index=rows.target_index,
        template=template.mean,
    )
    return len(rows.inputs), buffer.getvalue()


def generator_file(arm: str, job: GeneratorJob) -> str:
    """The file name of an arm's generator, as jobs and ``teachbench train`` write it."""
    return f"{arm}-{job.kind}-{job.source}-{job.input_mode}.pt"


def run_augment(session: Session, work: Workspace, params: AugmentParams, progress: JobProgress) -> dict:
    made = []
    for i, arm in enumerate(_arms(params)):
        rows, contents = augmented_npz(arm_data_from_db(session, arm), params)
        relative = f"{work.relative}/{arm}.npz"
        sha = atomic_write(work.path / f"{arm}.npz", contents)  # an artefact once published
        made.append(Dataset(arm=arm, params=params.model_dump(), rows=rows, artifact=relative, sha256=sha))
        progress((i + 1) / len(_arms(params)), f"{arm}: {rows:,} trajectory sets", None)
    session.add_all(made)
    session.flush()
    return {"dataset_ids": [d.id for d in made]}


def _train_models(
    session: Session, work: Workspace, params: TrainParams, progress: JobProgress, span=(0.0, 1.0)
) -> list[Model]:
    made: list[Model] = []
    lo, hi = span
    if params.model == "svm":
        selector, selector_meta = train_selector([arm_data_from_db(session, arm) for arm in ARMS], seed=params.seed)
        relative = f"{work.relative}/{SELECTOR_FILE}"
        sha = save_hand_selector(work.artifacts.path(relative), selector, selector_meta)
        made.append(
            Model(
                kind="svm",
                arm=None,
                params=params.model_dump(),
                metrics={
                    "cv_accuracy": selector.best_accuracy,
                    "best_c": selector.best_c,
                    "best_gamma": selector.best_gamma,
                },
                artifact=relative,
                sha256=sha,
            )
        )
        progress(hi, f"hand selector: {100 * selector.best_accuracy:.1f}% 10-fold accuracy", None)
        return made
    job, config = params.training_settings(params.model, params.fold)
    arms = _arms(params)
    robot, calibration_id = planner_robot(session, params)
    for i, arm in enumerate(arms):

        def on_epoch(epoch: EpochReport, i=i, arm=arm) -> None:
            share = (i + epoch.epoch / epoch.max_epochs) / len(arms)
            message = f"{arm} {job.kind}: epoch {epoch.epoch}, val {epoch.validation_loss:.4f}"
            progress(lo + (hi - lo) * share, message, epoch, series=f"{arm} {job.kind}")

        what = f"grasps synthesised every {job.synthesise_mm:g} mm, " if job.synthesise_mm else ""
        progress(lo + (hi - lo) * i / len(arms), f"{arm}: template and training set ({what}{job.rows:,} rows)", None)
        data = arm_data_from_db(session, arm, robot)
        generator, meta = train_arm_generator(
            data, job, config, on_epoch, progress.check, calibration_id=calibration_id
        )
        relative = f"{work.relative}/{generator_file(arm, job)}"
        sha = save_generator(work.artifacts.path(relative), generator, meta)
        last = meta.history[-1]
        made.append(
            Model(
                kind=job.kind,
                arm=arm,
                params=params.model_dump(),
                artifact=relative,
                sha256=sha,
                metrics={
                    "epochs": len(meta.history),
                    "one_pass": last.max_epochs == 1,  # fitted at once (MDC, GMR…): no epochs to count
                    "validation_loss": last.validation_loss,
                    "train_seconds": last.elapsed_s,
                    "training_rows": meta.training_rows,
                    "state_sha256": state_fingerprint(generator),  # equal exactly when the weights are
                    "calibration_id": calibration_id,  # the robot model it plans with (None: the URDF)
                },
            )
        )
    return made


def run_train(session: Session, work: Workspace, params: TrainParams, progress: JobProgress) -> dict:
    made = _train_models(session, work, params, progress)
    session.add_all(made)
    session.flush()
    return {"model_ids": [m.id for m in made]}


def _evaluate(
    session: Session,
    work: Workspace,
    models: list[Model],
    params: EvaluateParams | PipelineParams,
    progress: JobProgress,
    span: tuple[float, float],
) -> dict:
    """Evaluate ``models`` together (generators on held-out grasps, SVM, closed loop) into one
    report, read from their artefacts; each report entry is named by its model's artefact path
    (unique, unlike file names: two jobs both write ``left-gru-augmented-bench.pt``)."""
    generators = [(m.artifact, *load_generator(work.artifacts.path(m.artifact))) for m in models if m.arm]
    selectors = [load_hand_selector(work.artifacts.path(m.artifact))[0] for m in models if m.arm is None]
    arms = sorted({m.arm for m in models if m.arm} or set(ARMS))
    datas = {arm: arm_data_from_db(session, arm) for arm in arms}
    lo, hi = span

    def step(done: int, total: int) -> None:
        progress(lo + (hi - lo) * done / total, f"evaluating: step {done} of {total}", None)

    result = evaluate_models(
        generators,
        selectors[-1] if selectors else None,
        datas,
        getattr(params, "closed_loop", True),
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


def run_evaluate(session: Session, work: Workspace, params: EvaluateParams, progress: JobProgress) -> dict:
    models = [session.get(Model, i) for i in params.model_ids]
    missing = [i for i, m in zip(params.model_ids, models, strict=True) if m is None]
    if missing or not models:
        raise ValueError(f"params.model_ids: unknown models {missing}" if missing else "params.model_ids: empty")
    return _evaluate(session, work, models, params, progress, (0.0, 1.0))  # type: ignore[arg-type]


def run_pipeline(session: Session, work: Workspace, params: PipelineParams, progress: JobProgress) -> dict:
    """Template → augment → a generator per arm (the thesis's GRU unless ``model`` says another
    method) + SVM → evaluation, as one job."""
    train = TrainParams.model_validate(params.model_dump(exclude={"off_grid"}))
    models = _train_models(session, work, train, progress, (0.0, 0.75))
    models += _train_models(session, work, train.model_copy(update={"model": "svm"}), progress, (0.75, 0.8))
    # Rows are added only after the evaluation: a write transaction held open during a long
    # computation would lock SQLite against the job's own progress updates.
    result = _evaluate(session, work, models, params, progress, (0.8, 1.0))
    session.add_all(models)
    session.flush()
    return {"model_ids": [m.id for m in models], **result}


def run_study_job(session: Session, work: Workspace, params: StudyParams, progress: JobProgress) -> dict:
    """The study (server.jobs.study) on the Ray cluster at TEACHBENCH_RAY_ADDRESS or here one after
    another; its result, also in ``results.json``."""
    check_against_data(session, params)
    # The closed loop's hand selector learns from both arms, whichever arms the study trains.
    robot, _ = planner_robot(session, params)
    datas = {arm: arm_data_from_db(session, arm, robot) for arm in (ARMS if params.off_grid >= 0 else _arms(params))}
    total = len(params.methods) * len(_arms(params)) * params.folds * params.seeds
    finished: list[dict] = []

    def on_row(row: dict) -> None:
        finished.append(row)
        what = Configuration(row["method"], row["arm"], row["fold"], row["seed"])
        outcome = (
            f"held-out median {row['held_out_median_mm']:.1f} mm" if row["status"] == "succeeded" else row["error"]
        )
        progress(len(finished) / total, f"{len(finished)}/{total} {what}: {outcome}", None)

    if params.curve:
        points: list[dict] = []
        chains = sum(params.draws if s == "random" else 1 for s in params.strategies)
        expected = len(params.methods) * chains * len(params.counts)

        def on_point(point: dict) -> None:
            points.append(point)
            arms = ", ".join(
                f"{arm} loop {sum(a.get('loop', []))}/{len(a.get('loop', []))}" for arm, a in point["arms"].items()
            )
            progress(
                len(points) / expected,
                f"{point['method']} {point['strategy']} draw {point['draw']}, {point['count']} per arm: {arms}",
                None,
            )

        result = run_curve_study(datas, params, simulated_truth(), 1, on_point, progress.check)
        atomic_write(work.path / "results.json", json.dumps(result, indent=1).encode())
        return {**result, "report": work.relative}
    address = Settings().ray_address
    progress(0.0, f"{total} configurations on {executor_name(address)}", None)
    result = run_study(datas, params, address, on_row, progress.check, simulated_truth())
    atomic_write(work.path / "results.json", json.dumps(result, indent=1).encode())
    return {**result, "report": work.relative}


Runner = Callable[[Session, Workspace, Any, JobProgress], dict]
RUNNERS: dict[str, Runner] = {
    "augment": run_augment,
    "train": run_train,
    "evaluate": run_evaluate,
    "pipeline": run_pipeline,
    "study": run_study_job,
    "calibrate": run_calibrate,
}
