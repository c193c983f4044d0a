"""Per-arm training data: what the learning stages consume, and the splits of it by grasp.

Everything here is arrays; where they come from (files, the database) is the caller's business.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from server.formats import DataDir
from server.learning.template import motion_span, resample
from server.learning.transform import AugmentedSet, augment
from server.robot import workbench as wb
from server.robot.camera import CameraModel, pixel_to_plane, project
from server.robot.kinematics import Arm, arm_limits

InputMode = Literal["pixel", "bench"]
INPUT_MODES: tuple[InputMode, ...] = ("pixel", "bench")
INPUT_NAMES: dict[InputMode, tuple[str, ...]] = {
    "pixel": ("cx", "cy", "head_pitch", "head_yaw"),
    "bench": ("bench_x", "bench_y"),
}


@dataclass(frozen=True)
class ArmData:
    """One arm's demonstrations and target records."""

    arm: Arm
    rate_hz: float
    demos: list[np.ndarray]  # each (T_i,5)
    targets: np.ndarray  # (K,5) the taught final postures J_T
    observations: np.ndarray  # (M,4) rows (Cx, Cy, Hp, Hy), Cx/Cy in 0..1 of the image
    observation_target: np.ndarray  # (M,) index into targets
    camera: CameraModel = field(default_factory=CameraModel)

    def __post_init__(self) -> None:
        if not self.demos:
            raise ValueError(f"{self.arm} arm: no demonstrations")
        if len(self.targets) == 0 or len(self.observations) == 0:
            raise ValueError(f"{self.arm} arm: no target records with observations")

    def demo_target(self) -> np.ndarray:
        """``(D,)`` the target each demo grasps: the J_T nearest to where it ends."""
        ends = np.stack([d[-1] for d in self.demos])
        return np.argmin(np.linalg.norm(ends[:, None] - self.targets[None], axis=2), axis=1)


def observation_features(observations: np.ndarray, mode: InputMode, camera: CameraModel) -> np.ndarray:
    """The network's observation inputs for rows ``(M,4)`` (Cx, Cy, Hp, Hy).

    ``pixel``: the thesis's raw inputs, unchanged ``(M,4)``. ``bench``: the point on the cube's top
    plane that the pixel's viewing ray meets, given the head angles and the camera model ``(M,2)``
    (x, y in metres, torso frame): the same information with the head's geometry already undone.
    """
    observations = np.asarray(observations, float)
    if mode == "pixel":
        return observations
    points, valid = pixel_to_plane(camera, observations[:, :2], observations[:, 2], observations[:, 3], wb.CUBE_TOP_Z)
    if not valid.all():
        raise ValueError(f"{int((~valid).sum())} observations look above the horizon: no point on the bench")
    return points[:, :2]


def target_folds(target_count: int, test_fraction: float, rng: np.random.Generator) -> list[np.ndarray]:
    """Held-out target indices per fold: every target is held out in exactly one fold.

    With ``test_fraction`` 0.1 and 12 targets that is ten folds of one or two targets.
    """
    folds = max(2, min(target_count, round(1.0 / test_fraction)))
    return [np.sort(f) for f in np.array_split(rng.permutation(target_count), folds)]


def arm_data_from_records(
    arm: Arm,
    demos: list[tuple[np.ndarray, float]],
    targets: list[tuple[np.ndarray, np.ndarray]],
    camera: CameraModel | None = None,
) -> ArmData:
    """ArmData from demos ``[(samples (T,5), rate_hz)]`` and targets ``[(J_T (5,), observations (M,4))]``.

    Targets without observations are skipped; ValueError says what is missing.
    """
    targets = [(joints, obs) for joints, obs in targets if len(obs)]
    if not demos:
        raise ValueError(f"no {arm}-arm demonstrations")
    if not targets:
        raise ValueError(f"no {arm}-arm targets with observations")
    rates = {rate for _, rate in demos}
    if len(rates) > 1:
        raise ValueError(f"{arm}-arm demos have different rates {sorted(rates)}; a template needs one rate")
    return ArmData(
        arm=arm,
        rate_hz=rates.pop(),
        demos=[samples for samples, _ in demos],
        targets=np.stack([joints for joints, _ in targets]),
        observations=np.concatenate([np.asarray(obs, float) for _, obs in targets]),
        observation_target=np.concatenate([np.full(len(obs), i) for i, (_, obs) in enumerate(targets)]),
        camera=camera or CameraModel(),
    )


def arm_data(data: DataDir, arm: Arm, camera: CameraModel | None = None) -> ArmData:
    """One arm's share of a loaded data directory (rejected demos left out)."""
    return arm_data_from_records(
        arm,
        [(d.samples, d.rate_hz) for d in data.demos if d.arm == arm and d.meta.get("status") != "rejected"],
        [
            (t.joints, [[o.cx, o.cy, o.head_pitch, o.head_yaw] for o in t.observations])
            for t in data.targets
            if t.arm == arm
        ],
        camera,
    )


def with_interpolated_targets(data: ArmData, held_out: np.ndarray, steps: int) -> ArmData:
    """``data`` plus grasps interpolated between neighbouring training targets (not the held-out).

    Neighbours are targets whose marks lie within 1.5 × the typical spacing on the bench (rows,
    columns and diagonals of a grid). For t = 1/(steps+1) … steps/(steps+1) the new J_T is
    (1−t)·J_a + t·J_b and its mark the same blend of the two marks; each observation of target a
    sees the blended mark at its own head angles, through the camera model. On the example grid
    (5 cm spacing) joint-space blending lands the grasp point 1.2 mm (median) from the blended mark.
    This goes beyond the thesis: it teaches the network that grasps vary smoothly between the taught
    ones, instead of leaving that to chance.
    """
    if steps < 1:
        return data
    marks = np.stack(
        [
            observation_features(data.observations[data.observation_target == k], "bench", data.camera).mean(axis=0)
            for k in range(len(data.targets))
        ]
    )
    training = [k for k in range(len(data.targets)) if k not in set(held_out.tolist())]
    distance = np.linalg.norm(marks[:, None] - marks[None], axis=2)
    np.fill_diagonal(distance, np.inf)
    spacing = np.median(distance[training][:, training].min(axis=1))
    targets, observations, owners = [data.targets], [data.observations], [data.observation_target]
    next_index = len(data.targets)
    for a in training:
        for b in training:
            if b <= a or distance[a, b] > 1.5 * spacing:
                continue
            for t in np.arange(1, steps + 1) / (steps + 1):
                mark = np.array([*((1 - t) * marks[a] + t * marks[b]), wb.CUBE_TOP_Z])
                heads = data.observations[data.observation_target == a][:, 2:]
                uv, depth = project(data.camera, np.tile(mark, (len(heads), 1)), heads[:, 0], heads[:, 1])
                seen = (depth > 0) & np.all((uv > 0) & (uv < 1), axis=1)
                if not seen.any():
                    continue
                targets.append(((1 - t) * data.targets[a] + t * data.targets[b])[None])
                observations.append(np.column_stack([uv[seen], heads[seen]]))
                owners.append(np.full(int(seen.sum()), next_index))
                next_index += 1
    return replace(
        data,
        targets=np.concatenate(targets),
        observations=np.concatenate(observations),
        observation_target=np.concatenate(owners),
    )


TrainingSource = Literal["augmented", "original"]
TRAINING_SOURCES: tuple[TrainingSource, ...] = ("augmented", "original")


def training_set(
    data: ArmData,
    template: np.ndarray,
    mode: InputMode,
    source: TrainingSource,
    held_out: np.ndarray,
    starts_per_observation: int,
    rng: np.random.Generator,
) -> AugmentedSet:
    """Rows for the targets not in ``held_out``: inputs ``(N,F)``, trajectories ``(N,S,5)``.

    ``augmented``: the transform model re-targets ``template`` ``(S,5)`` to every (J_T,
    observation) × random start. ``original``: the demos themselves (trimmed and resampled to S
    steps), each paired with every observation of the target it grasps — the thesis's baseline.
    """
    features = observation_features(data.observations, mode, data.camera)
    keep = ~np.isin(data.observation_target, held_out)
    if not keep.any():
        raise ValueError("every target is held out: nothing left to train on")
    if source == "augmented":
        lower, upper = arm_limits(data.arm)
        return augment(
            template,
            data.targets,
            features[keep],
            data.observation_target[keep],
            starts_per_observation,
            lower,
            upper,
            rng,
        )
    steps = len(template)
    demo_target = data.demo_target()
    inputs, trajectories, owners = [], [], []
    for demo, target in zip(data.demos, demo_target, strict=True):
        if target in held_out:
            continue
        first, last = motion_span(demo, data.rate_hz)
        path = resample(demo[first : last + 1], steps)
        for row in np.flatnonzero(keep & (data.observation_target == target)):
            inputs.append(np.concatenate([features[row], path[0]]))
            trajectories.append(path)
            owners.append(target)
    if not inputs:
        raise ValueError("no demonstration grasps a training target")
    return AugmentedSet(
        np.asarray(inputs, np.float32), np.asarray(trajectories, np.float32), np.asarray(owners, np.int64)
    )
