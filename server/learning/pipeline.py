"""The stages put together: template → training set → generator / hand selector (evaluation is
``server.evaluation``'s).

These are the functions the CLI and the background jobs call; each takes arrays (``ArmData``)
and returns models with self-describing metadata.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from server.learning.dataset import (
    INPUT_NAMES,
    ArmData,
    InputMode,
    grasp_offsets,
    local_templates,
    target_folds,
    target_marks,
    training_set,
    with_synthesised_targets,
)
from server.learning.hand_selector import ARM_LABEL, HandSelector, fit_hand_selector
from server.learning.methods import METHODS, FitContext, TrajectoryGenerator
from server.learning.methods.base import play_duration_s
from server.learning.policy import ArmPolicy
from server.learning.refine import TaughtCorrections, taught_corrections
from server.learning.specs import GeneratorJob, GeneratorMeta, TemplateMeta
from server.learning.template import Template, average_template
from server.learning.training import EpochReport, Heartbeat, Progress, TrainConfig
from server.robot.robot_model import RobotModel


def held_out_folds(data: ArmData, test_fraction: float = 0.1, seed: int = 0) -> list[np.ndarray]:
    """The rotating held-out target folds of ``data`` (each target held out in exactly one)."""
    return target_folds(len(data.targets), test_fraction, np.random.default_rng(seed))


def held_out_targets(data: ArmData, job: GeneratorJob) -> np.ndarray:
    folds = held_out_folds(data, job.test_fraction, job.seed)
    if not 0 <= job.fold < len(folds):
        raise ValueError(f"fold {job.fold} out of range: {len(folds)} folds for {len(data.targets)} targets")
    return folds[job.fold]


def train_arm_generator(
    data: ArmData,
    job: GeneratorJob,
    config: TrainConfig | None = None,
    progress: Progress | None = None,
    heartbeat: Heartbeat | None = None,
    held_out: np.ndarray | None = None,
    calibration_id: int | None = None,
) -> tuple[TrajectoryGenerator, GeneratorMeta]:
    """Train one arm's generator holding out ``held_out`` targets (default: ``job``'s fold); returns
    it and its checkpoint metadata. ``data.robot`` is the planner's model of the robot (from the
    calibration ``calibration_id``, when one)."""
    template = average_template(data.demos, data.rates_hz, method=job.template_method)
    held_out = held_out_targets(data, job) if held_out is None else np.asarray(held_out, int)
    synthesis = job.synthesise_mm / 1000 if job.source == "augmented" else 0.0
    widened = with_synthesised_targets(data, held_out, synthesis)
    training_observations = int(np.isin(widened.observation_target, held_out, invert=True).sum())
    per_observation = max(1, -(-job.rows // max(1, training_observations)))
    shapes = local_templates(widened, job.template_method) if job.local_templates else template.mean
    rows = training_set(
        widened, shapes, job.input_mode, job.source, held_out, per_observation, np.random.default_rng(job.seed)
    )
    if job.kind not in METHODS:
        raise ValueError(f"unknown generator method {job.kind!r}: one of {', '.join(METHODS)}")
    config = config or TrainConfig()
    offset = training_grasp_offset(data, held_out)
    taught = None
    if job.refine:  # the served final posture keeps the taught J_T at the training targets
        training = np.setdiff1d(np.arange(len(data.targets)), held_out)
        marks = target_marks(data)[training, :2]
        taught = taught_corrections(data.arm, data.targets[training], marks, offset, data.robot)
    context = FitContext(template, config, progress, heartbeat, dict(job.settings))
    generator, history = METHODS[job.kind].fit(rows.inputs, rows.trajectories, context)
    meta = GeneratorMeta(
        arm=data.arm,
        job=job,
        method=METHODS[job.kind].describe(),
        train=config,
        inputs=[*INPUT_NAMES[job.input_mode], *(f"start_{j}" for j in range(5))],
        template=template_meta(template),
        held_out=held_out.tolist(),
        held_out_joints=data.targets[held_out].tolist(),
        grasp_offset=offset.tolist(),
        robot={k: v for k, v in data.robot.as_dict().items() if v},
        calibration_id=calibration_id,
        taught_marks=taught.marks_xy.tolist() if taught else [],
        taught_corrections=taught.corrections.tolist() if taught else [],
        synthesised_targets=int(len(widened.targets) - len(data.targets)),
        training_rows=int(len(rows.inputs)),
        history=history,
    )
    return generator, meta


def train_arm_generators(
    datas: dict[str, ArmData],
    job: GeneratorJob,
    config: TrainConfig,
    on_epoch: Callable[[str, EpochReport], None] = lambda arm, epoch: None,
    heartbeat: Heartbeat | None = None,
    calibration_id: int | None = None,
    before_each: Callable[[int, str], None] = lambda index, arm: None,
) -> dict[str, tuple[TrajectoryGenerator, GeneratorMeta]]:
    """``train_arm_generator`` for each arm of ``datas`` in turn, as a train job, a pipeline and
    ``teachbench train`` do it: ``before_each(index, arm)`` before an arm starts, its epochs to
    ``on_epoch(arm, epoch)``."""
    trained = {}
    for index, (arm, data) in enumerate(datas.items()):
        before_each(index, arm)

        def progress(epoch: EpochReport, arm: str = arm) -> None:
            on_epoch(arm, epoch)

        trained[arm] = train_arm_generator(data, job, config, progress, heartbeat, calibration_id=calibration_id)
    return trained


def training_grasp_offset(data: ArmData, held_out: np.ndarray) -> np.ndarray:
    """``(3,)`` the median offset from mark to taught grasp point over the training targets."""
    training = np.setdiff1d(np.arange(len(data.targets)), held_out)
    offsets = grasp_offsets(data.arm, data.targets[training], target_marks(data)[training], data.robot)
    return np.median(offsets, axis=0)


def template_meta(template: Template) -> TemplateMeta:
    return TemplateMeta(
        mean=template.mean.tolist(),
        spread=template.spread.tolist(),
        demo_count=template.demo_count,
        duration_s=template.duration_s,
        method=template.method,
    )


def selector_rows(datas: list[ArmData]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Observation rows ``(N,4)`` (Cx, Cy, Hp, Hy), arm labels ``(N,)`` and the placement each
    row sees ``(N,)`` (a number per arm's target, unique across arms) from both arms' observations."""
    observations = np.concatenate([d.observations for d in datas])
    labels = np.concatenate([np.full(len(d.observations), ARM_LABEL[d.arm]) for d in datas])
    if len(set(labels.tolist())) < 2:
        raise ValueError("the hand selector needs observations of both arms' targets")
    first = np.cumsum([0, *(len(d.targets) for d in datas[:-1])])
    placements = np.concatenate([d.observation_target + start for d, start in zip(datas, first, strict=True)])
    return observations, labels, placements


def train_selector(
    datas: list[ArmData], folds: int = 10, seed: int = 0, inputs: InputMode = "bench"
) -> tuple[HandSelector, dict]:
    """The hand selector on both arms' observations, learning on ``inputs`` (bench: through the
    planner's model of the camera, ``datas``' robot)."""
    observations, labels, placements = selector_rows(datas)
    selector = fit_hand_selector(
        observations, labels, inputs, datas[0].robot, folds=folds, seed=seed, placements=placements
    )
    return selector, {"rows": int(len(labels)), "folds": folds, "seed": seed, **selector.summary()}


def held_out_indices(data: ArmData, meta: GeneratorMeta) -> np.ndarray:
    """The held-out targets of a checkpoint, found in ``data`` by their joint values."""
    wanted = np.asarray(meta.held_out_joints, float)
    distance = np.linalg.norm(wanted[:, None] - data.targets[None], axis=2)
    if len(wanted) == 0 or distance.min(axis=1).max() > 1e-4:
        raise ValueError(f"the {data.arm}-arm model's held-out targets are not in this data set")
    return distance.argmin(axis=1)


def policy_from_meta(generator: TrajectoryGenerator, meta: GeneratorMeta, refine: bool | None = None) -> ArmPolicy:
    """How a checkpoint acts; ``refine`` overrides its job's choice (to measure it both ways)."""
    refine = meta.job.refine if refine is None else refine
    offset = np.asarray(meta.grasp_offset) if refine and meta.grasp_offset is not None else None
    duration = play_duration_s(generator, meta.template.duration_s)
    taught = None
    if offset is not None and meta.taught_marks:
        taught = TaughtCorrections(np.asarray(meta.taught_marks, float), np.asarray(meta.taught_corrections, float))
    return ArmPolicy(
        meta.arm,  # type: ignore[arg-type]
        generator,
        meta.job.input_mode,
        duration,
        offset,
        RobotModel.from_dict(meta.robot),
        taught,
    )
