"""What each job kind does: the learning library's functions on the database's data.

Every kind writes its files into a fresh artefact directory and adds its rows in one final
transaction; a failure or a cancel removes the directory, so nothing half-written remains.
"""

from __future__ import annotations

import io
import json
import shutil
from typing import Any, Protocol

import numpy as np
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from server.config import Settings
from server.fileio import atomic_write
from server.formats import FormatError
from server.jobs.study import Configuration, configurations, run_study
from server.learning.checkpoint import load_generator, load_hand_selector, save_generator, save_hand_selector
from server.learning.dataset import (
    INPUT_MODES,
    TRAINING_SOURCES,
    ArmData,
    arm_data_from_records,
    target_folds,
    training_set,
)
from server.learning.generators import RECURRENT_KINDS
from server.learning.methods import METHODS
from server.learning.pipeline import THESIS_ROWS_PER_ARM, GeneratorJob, train_arm_generator, train_selector
from server.learning.report import write_report
from server.learning.study import SELECTOR_FILE, evaluate_models, method_table, results_by_method
from server.learning.template import TEMPLATE_METHODS, average_template
from server.learning.train import EpochReport, TrainConfig
from server.robot.kinematics import ARMS
from storage.artifacts import ArtifactStore
from storage.models import Dataset, Demo, Model, Target

# What a job does unless its params say otherwise: the preset's values over the kind's defaults.
# ``teachbench`` generalises over the bench (bench-point inputs, grasps synthesised on a 1 cm grid
# between the taught ones, the final posture refined onto the seen mark) with a fixed epoch budget,
# so the same seed gives the same model on a busy or an idle machine; ``thesis`` is Gao's method as
# published (pixel inputs, the thesis-size augmented set, nothing synthesised or refined).
# ``max_minutes`` is a safety net only: training ends on its epoch budget or patience.
PRESETS: dict[str, dict[str, Any]] = {
    "teachbench": {"input_mode": "bench", "rows": 30_000, "synthesise": 10.0, "refine": True, "local_templates": True},
    "thesis": {
        "input_mode": "pixel",
        "rows": THESIS_ROWS_PER_ARM,
        "synthesise": 0.0,
        "refine": False,
        "local_templates": False,
    },
}
_TRAINING = {"template": "mean", "epochs": 12, "batch_size": 512, "max_minutes": 30.0, "seed": 0}
DEFAULTS: dict[str, dict[str, Any]] = {
    "augment": {"arm": "both", "rows": THESIS_ROWS_PER_ARM, "template": "mean", "input_mode": "pixel", "seed": 0},
    "train": {
        "preset": "teachbench",
        **PRESETS["teachbench"],
        **_TRAINING,
        "model": "gru",
        "arm": "both",
        "source": "augmented",
        "fold": 0,
        "learning_rate": 1e-3,
        "patience": 4,
    },
    "evaluate": {"model_ids": [], "off_grid": 24, "closed_loop": True, "seed": 0},
    "pipeline": {"preset": "teachbench", **PRESETS["teachbench"], **_TRAINING, "model": "gru", "off_grid": 48},
    # Many trainings, each on its own (server.jobs.study): method × arm × held-out fold × seed.
    "study": {
        "preset": "teachbench",
        **PRESETS["teachbench"],
        **_TRAINING,
        "kinds": ["gru", "gmr", "promp"],
        "arm": "both",
        "folds": 2,
        "seeds": 1,
        "source": "augmented",
        "learning_rate": 1e-3,
        "patience": 4,
    },
}
CHOICES = {
    "preset": tuple(PRESETS),
    "arm": ("both", *ARMS),
    "model": (*METHODS, "svm"),
    "source": TRAINING_SOURCES,
    "input_mode": INPUT_MODES,
    "template": TEMPLATE_METHODS,
}


# Inclusive bounds of every number a job takes: far beyond sensible values, short of absurd ones.
BOUNDS: dict[str, tuple[float, float]] = {
    "rows": (100, 2_000_000),  # fewer rows than observations would leave grasps out
    "epochs": (1, 10_000),
    "batch_size": (1, 65_536),
    "learning_rate": (1e-7, 1.0),
    "patience": (1, 10_000),
    "max_minutes": (0.05, 24 * 60),
    "fold": (0, 99),
    "synthesise": (0.0, 100.0),
    "off_grid": (0, 1_000),
    "folds": (1, 99),
    "seeds": (1, 100),
    "seed": (0, 2**32 - 1),
}
MAX_MODEL_IDS = 100


# Rough costs on a 2-core machine like the one the bench ran on (``make bench``): the GRU trains
# at ~20,000 rows per second per epoch (batch 512, 2 threads); the one-pass methods take 10-50 s
# per arm; evaluating one generator ~25 s; one closed-loop trial ~0.3 s.
RECURRENT_ROWS_PER_S = 20_000
ONE_PASS_S = 45.0
EVALUATION_S = 25.0
TRIAL_S = 0.3


def estimate_seconds(kind: str, params: dict[str, Any]) -> dict[str, float]:
    """A validated job's rough duration on this kind of machine, by stage, and in total."""
    arms = 1 if params.get("arm", "both") != "both" else 2
    stages: dict[str, float] = {}

    def training_s(rows_per_s: float) -> float:  # one recurrent training, which max_minutes stops
        return min(params["rows"] * params["epochs"] / rows_per_s, 60 * params["max_minutes"])

    if kind == "study":
        recurrent = sum(k in RECURRENT_KINDS for k in params["kinds"])
        per_seed_fold_arm = recurrent * training_s(0.8 * RECURRENT_ROWS_PER_S)
        per_seed_fold_arm += (len(params["kinds"]) - recurrent) * ONE_PASS_S + len(params["kinds"]) * EVALUATION_S
        stages["configurations, one after another"] = arms * params["folds"] * params["seeds"] * per_seed_fold_arm
    if kind in ("train", "pipeline") and params.get("model") != "svm":
        recurrent = params["model"] in RECURRENT_KINDS
        stages["training"] = arms * (training_s(RECURRENT_ROWS_PER_S) if recurrent else ONE_PASS_S)
    if kind == "augment":
        stages["augmentation"] = arms * params["rows"] / 500_000
    if kind in ("evaluate", "pipeline"):
        generators = len(params.get("model_ids", [])) or arms
        stages["evaluation"] = generators * EVALUATION_S
        if params.get("closed_loop", True):
            # One loop for an arm's first generator, one more per further generator, each again
            # without refinement where it refines (server.learning.study.evaluate_models).
            loops = (1 + max(0, generators - arms)) * (2 if params.get("refine") else 1)
            stages["closed loop"] = loops * (24 + params["off_grid"]) * TRIAL_S
    return {**stages, "total": sum(stages.values())}


def choices_for(kind: str) -> dict[str, tuple[str, ...]]:
    """The allowed values of a job kind's choice parameters (a pipeline's ``model`` is a generator
    method: the pipeline always trains the SVM as well)."""
    allowed = {k: v for k, v in CHOICES.items() if k in DEFAULTS[kind]}
    if kind == "pipeline":
        allowed["model"] = tuple(METHODS)
    return allowed


def validate_params(kind: str, params: dict[str, Any]) -> dict[str, Any]:
    """The job's parameters with defaults filled in, every value's type and range checked;
    FormatError (a ValueError) names every bad one, "; "-separated."""
    defaults = DEFAULTS[kind]
    unknown = set(params) - set(defaults)
    if unknown:
        raise FormatError(f"params: unknown {sorted(unknown)[:10]} for a {kind} job (known: {sorted(defaults)})")
    preset = params.get("preset", defaults.get("preset"))
    if "preset" in defaults and preset not in PRESETS:
        raise FormatError(f"params.preset: {preset!r:.100} is not one of {tuple(PRESETS)}")
    merged = {**defaults, **(PRESETS[preset] if "preset" in defaults else {}), **params}
    allowed = choices_for(kind)
    problems = []
    for key, value in merged.items():
        problem = _problem(key, value, defaults[key], allowed)
        if problem:
            problems.append(f"params.{key}: {problem}")
        elif isinstance(defaults[key], int | float) and not isinstance(defaults[key], bool):
            merged[key] = type(defaults[key])(value)
    if problems:
        raise FormatError("; ".join(problems))
    return merged


def _problem(key: str, value: Any, default: Any, allowed: dict[str, tuple[str, ...]]) -> str | None:
    """What is wrong with one parameter's value, or None."""
    if key in allowed:
        return (
            None if isinstance(value, str) and value in allowed[key] else f"{value!r:.100} is not one of {allowed[key]}"
        )
    if isinstance(default, bool):
        return None if isinstance(value, bool) else "must be true or false"
    if isinstance(default, int | float):
        lo, hi = BOUNDS[key]
        if not isinstance(value, int | float) or isinstance(value, bool) or not lo <= value <= hi:
            return f"must be a number in {lo:g}..{hi:g}, got {value!r:.100}"
        if isinstance(default, int) and value != int(value):
            return f"must be a whole number, got {value!r}"
        return None
    if key == "model_ids" and (
        not isinstance(value, list)
        or len(value) > MAX_MODEL_IDS
        or not all(isinstance(i, int) and not isinstance(i, bool) and 0 < i < 2**63 for i in value)
    ):
        return f"must be a list of at most {MAX_MODEL_IDS} model ids"
    if key == "kinds" and (
        not isinstance(value, list)
        or not value
        or not all(isinstance(k, str) and k in METHODS for k in value)
        or len(set(value)) != len(value)
    ):
        return f"must be a list of distinct generator methods from {tuple(METHODS)}, got {value!r:.100}"
    return None


class Report(Protocol):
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


def arm_data_from_db(session: Session, arm: str) -> ArmData:
    """One arm's usable data: demos not rejected, targets with at least one observation."""
    demos = session.scalars(select(Demo).where(Demo.arm == arm, Demo.status != "rejected").order_by(Demo.id))
    targets = _usable_targets(session, arm)
    return arm_data_from_records(
        arm,  # type: ignore[arg-type]
        [(d.used, d.rate_hz) for d in demos],
        [(t.array, [[o.cx, o.cy, o.head_pitch, o.head_yaw] for o in t.observations]) for t in targets],
    )


def training_settings(params: dict) -> tuple[GeneratorJob, TrainConfig]:
    """A validated train job's params as the learning library's job and optimiser settings."""
    job = GeneratorJob(
        params["model"],
        params["source"],
        params["input_mode"],
        params["template"],
        params["rows"],
        fold=params["fold"],
        seed=params["seed"],
        synthesise_mm=params["synthesise"],
        refine=params["refine"],
        local_templates=params["local_templates"],
    )
    config = TrainConfig(
        params["learning_rate"],
        params["batch_size"],
        params["epochs"],
        params["patience"],
        max_seconds=60 * params["max_minutes"],
        seed=params["seed"],
    )
    return job, config


def _arms(params: dict) -> tuple[str, ...]:
    return ARMS if params.get("arm", "both") == "both" else (params["arm"],)


def check_against_data(session: Session, kind: str, params: dict) -> None:
    """FormatError, when the job is submitted rather than minutes later in a worker, for what the
    stored data cannot give: a held-out fold (a train job's ``fold``, a study's ``folds``) that the
    arm's targets do not make."""
    key = {"train": "fold", "study": "folds"}.get(kind)
    if key is None or params.get("model") == "svm":
        return
    for arm in _arms(params):
        query = select(func.count(Target.id)).where(Target.arm == arm, Target.observations.any())
        targets = session.scalar(query) or 0
        available = len(target_folds(targets, GeneratorJob.test_fraction, np.random.default_rng(0)))
        if params[key] + (key == "fold") > available:
            asked = f"fold {params[key]}" if key == "fold" else f"{params[key]} folds"
            raise FormatError(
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


def run_augment(session: Session, work: Workspace, params: dict, report: Report) -> dict:
    made = []
    for i, arm in enumerate(_arms(params)):
        data = arm_data_from_db(session, arm)
        template = average_template(data.demos, data.rates_hz, method=params["template"])
        rows = training_set(
            data,
            template.mean,
            params["input_mode"],
            "augmented",
            np.array([], int),
            -(-params["rows"] // len(data.observations)),
            np.random.default_rng(params["seed"]),
        )
        buffer = io.BytesIO()
        np.savez(
            buffer,
            inputs=rows.inputs,
            trajectories=rows.trajectories,
            target_index=rows.target_index,
            template=template.mean,
        )
        relative = f"{work.relative}/{arm}.npz"
        sha = atomic_write(work.path / f"{arm}.npz", buffer.getvalue())  # an artefact once published
        made.append(Dataset(arm=arm, params=params, rows=len(rows.inputs), artifact=relative, sha256=sha))
        report((i + 1) / len(_arms(params)), f"{arm}: {len(rows.inputs):,} trajectory sets", None)
    session.add_all(made)
    session.flush()
    return {"dataset_ids": [d.id for d in made]}


def _train_models(session: Session, work: Workspace, params: dict, report: Report, span=(0.0, 1.0)) -> list[Model]:
    made: list[Model] = []
    lo, hi = span
    if params["model"] == "svm":
        selector, meta = train_selector([arm_data_from_db(session, arm) for arm in ARMS], seed=params["seed"])
        relative = f"{work.relative}/{SELECTOR_FILE}"
        sha = save_hand_selector(work.artifacts.path(relative), selector, meta)
        made.append(
            Model(
                kind="svm",
                arm=None,
                params=params,
                metrics={
                    "cv_accuracy": selector.best_accuracy,
                    "best_c": selector.best_c,
                    "best_gamma": selector.best_gamma,
                },
                artifact=relative,
                sha256=sha,
            )
        )
        report(hi, f"hand selector: {100 * selector.best_accuracy:.1f}% 10-fold accuracy", None)
        return made
    job, config = training_settings(params)
    arms = _arms(params)
    for i, arm in enumerate(arms):

        def on_epoch(epoch: EpochReport, i=i, arm=arm) -> None:
            share = (i + epoch.epoch / epoch.max_epochs) / len(arms)
            message = f"{arm} {job.kind}: epoch {epoch.epoch}, val {epoch.validation_loss:.4f}"
            report(lo + (hi - lo) * share, message, epoch, series=f"{arm} {job.kind}")

        what = f"grasps synthesised every {job.synthesise_mm:g} mm, " if job.synthesise_mm else ""
        report(lo + (hi - lo) * i / len(arms), f"{arm}: template and training set ({what}{job.rows:,} rows)", None)
        generator, meta = train_arm_generator(arm_data_from_db(session, arm), job, config, on_epoch, report.check)
        relative = f"{work.relative}/{arm}-{job.kind}-{job.source}-{job.input_mode}.pt"
        sha = save_generator(work.artifacts.path(relative), generator, meta)
        last = meta["history"][-1]
        made.append(
            Model(
                kind=job.kind,
                arm=arm,
                params=params,
                artifact=relative,
                sha256=sha,
                metrics={
                    "epochs": len(meta["history"]),
                    "one_pass": last["max_epochs"] == 1,  # fitted at once (MDC, GMR…): no epochs to count
                    "validation_loss": last["validation_loss"],
                    "train_seconds": last["elapsed_s"],
                    "training_rows": meta["training_rows"],
                },
            )
        )
    return made


def run_train(session: Session, work: Workspace, params: dict, report: Report) -> dict:
    made = _train_models(session, work, params, report)
    session.add_all(made)
    session.flush()
    return {"model_ids": [m.id for m in made]}


def _evaluate(session: Session, work: Workspace, models: list[Model], params: dict, report: Report, span) -> dict:
    """Evaluate ``models`` together (generators on held-out grasps, SVM, closed loop) into one
    report, read from their artefacts; each report entry is named by its model's artefact path
    (unique, unlike file names: two jobs both write ``left-gru-augmented-bench.pt``)."""
    generators = [(m.artifact, *load_generator(work.artifacts.path(m.artifact))) for m in models if m.arm]
    selectors = [load_hand_selector(work.artifacts.path(m.artifact))[0] for m in models if m.arm is None]
    arms = sorted({m.arm for m in models if m.arm} or set(ARMS))
    datas = {arm: arm_data_from_db(session, arm) for arm in arms}
    lo, hi = span

    def step(done: int, total: int) -> None:
        report(lo + (hi - lo) * done / total, f"evaluating: step {done} of {total}", None)

    result = evaluate_models(
        generators,
        selectors[-1] if selectors else None,
        datas,
        params.get("closed_loop", True),
        params["off_grid"],
        params["seed"],
        step,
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


def run_evaluate(session: Session, work: Workspace, params: dict, report: Report) -> dict:
    models = [session.get(Model, i) for i in params["model_ids"]]
    missing = [i for i, m in zip(params["model_ids"], models, strict=True) if m is None]
    if missing or not models:
        raise ValueError(f"params.model_ids: unknown models {missing}" if missing else "params.model_ids: empty")
    return _evaluate(session, work, models, params, report, (0.0, 1.0))  # type: ignore[arg-type]


def run_pipeline(session: Session, work: Workspace, params: dict, report: Report) -> dict:
    """Template → augment → a generator per arm (the thesis's GRU unless ``model`` says another
    method) + SVM → evaluation, as one job."""
    train = validate_params(
        "train",
        {
            k: params[k]
            for k in (
                "preset",
                "model",
                "input_mode",
                "template",
                "rows",
                "synthesise",
                "refine",
                "local_templates",
                "epochs",
                "batch_size",
                "max_minutes",
                "seed",
            )
        },
    )
    models = _train_models(session, work, train, report, (0.0, 0.75))
    models += _train_models(session, work, {**train, "model": "svm"}, report, (0.75, 0.8))
    # Rows are added only after the evaluation: a write transaction held open during a long
    # computation would lock SQLite against the job's own progress updates.
    result = _evaluate(session, work, models, params, report, (0.8, 1.0))
    session.add_all(models)
    session.flush()
    return {"model_ids": [m.id for m in models], **result}


def run_study_job(session: Session, work: Workspace, params: dict, report: Report) -> dict:
    """Every configuration (method × arm × held-out fold × seed) trained and evaluated on its own,
    on the Ray cluster at TEACHBENCH_RAY_ADDRESS or here one after another; the results table
    (means per arm and method) and every configuration's row in the result and ``results.json``."""
    arms = _arms(params)
    check_against_data(session, "study", params)
    datas = {arm: arm_data_from_db(session, arm) for arm in arms}
    todo = configurations(params["kinds"], arms, params["folds"], params["seeds"])

    def settings(c: Configuration) -> tuple[GeneratorJob, TrainConfig]:
        return training_settings({**params, "model": c.kind, "fold": c.fold, "seed": c.seed})

    finished: list[dict] = []

    def on_row(row: dict) -> None:
        finished.append(row)
        what = Configuration(row["kind"], row["arm"], row["fold"], row["seed"])
        outcome = (
            f"held-out median {row['held_out_median_mm']:.1f} mm" if row["status"] == "succeeded" else row["error"]
        )
        report(len(finished) / len(todo), f"{len(finished)}/{len(todo)} {what}: {outcome}", None)

    address = Settings().ray_address
    executor = f"Ray at {address}" if address else "this worker, one after another"
    report(0.0, f"{len(todo)} configurations on {executor}", None)
    rows, wall_seconds = run_study(datas, todo, settings, address, on_row, report.check)
    table = method_table(results_by_method(rows)) if any(r["status"] == "succeeded" for r in rows) else []
    result = {
        "configurations": len(todo),
        "succeeded": sum(r["status"] == "succeeded" for r in rows),
        "failed": sum(r["status"] == "failed" for r in rows),
        "executor": executor,
        "wall_seconds": wall_seconds,
        "table": table,
        "rows": rows,
    }
    atomic_write(work.path / "results.json", json.dumps(result, indent=1).encode())
    return {**result, "report": work.relative}


RUNNERS = {
    "augment": run_augment,
    "train": run_train,
    "evaluate": run_evaluate,
    "pipeline": run_pipeline,
    "study": run_study_job,
}
