"""Per-arm training data: what the learning stages consume, and the splits of it by grasp.

Everything here is arrays; where they come from (files, the database) is the caller's business.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
import numpy.typing as npt

from server.core.records import DataDir
from server.learning.template import TemplateMethod, average_template, motion_span, resample
from server.learning.transform import AugmentedSet, augment
from server.robot import workbench as wb
from server.robot.camera import CameraModel, pixel_to_plane, project
from server.robot.kinematics import Arm, IKResult, arm_fk, arm_limits, solve_grasp_ik
from server.robot.robot_model import URDF_MODEL, RobotModel

# A synthesised grasp may turn the hand this far (rad) from the blend of the taught ones nearby.
SYNTHESIS_APPROACH_TOL = 0.3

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
    rates_hz: tuple[float, ...]  # each demo's sampling rate
    demos: list[np.ndarray]  # each (T_i,5)
    targets: np.ndarray  # (K,5) the taught final postures J_T
    observations: np.ndarray  # (M,4) rows (Cx, Cy, Hp, Hy), Cx/Cy in 0..1 of the image
    observation_target: np.ndarray  # (M,) index into targets
    camera: CameraModel = field(default_factory=CameraModel)
    robot: RobotModel = URDF_MODEL  # the planner's model of the robot: the URDF, or a calibration of it

    def __post_init__(self) -> None:
        if not self.demos:
            raise ValueError(f"{self.arm} arm: no demonstrations")
        if len(self.targets) == 0 or len(self.observations) == 0:
            raise ValueError(f"{self.arm} arm: no target records with observations")

    def demo_target(self) -> np.ndarray:
        """``(D,)`` the target each demo grasps (``nearest_targets``)."""
        return nearest_targets(np.stack([d[-1] for d in self.demos]), self.targets)


def nearest_targets(ends: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """``(D,)`` for each final posture ``ends`` ``(D,5)``, the index of the J_T among ``targets``
    ``(K,5)`` nearest to it: the target a demo grasps."""
    return np.argmin(np.linalg.norm(ends[:, None] - targets[None], axis=2), axis=1)


def observation_features(
    observations: np.ndarray, mode: InputMode, camera: CameraModel, robot: RobotModel = URDF_MODEL
) -> np.ndarray:
    """The network's observation inputs for rows ``(M,4)`` (Cx, Cy, Hp, Hy).

    ``pixel``: the thesis's raw inputs, unchanged ``(M,4)``. ``bench``: the point on the cube's top
    plane that the pixel's viewing ray meets, given the head angles, the camera model and ``robot``'s
    camera mount ``(M,2)`` (x, y in metres, torso frame): the same information with the head's
    geometry already undone.
    """
    observations = np.asarray(observations, float)
    if mode == "pixel":
        return observations
    points, valid = pixel_to_plane(
        camera, observations[:, :2], observations[:, 2], observations[:, 3], wb.CUBE_TOP_Z, robot
    )
    if not valid.all():
        raise ValueError(f"{int((~valid).sum())} observations look above the horizon: no point on the bench")
    return points[:, :2]


def target_folds(target_count: int, test_fraction: float, rng: np.random.Generator) -> list[np.ndarray]:
    """Held-out target indices per fold: every target is held out in exactly one fold.

    With ``test_fraction`` 0.1 and 12 targets that is ten folds of one or two targets.
    """
    folds = max(2, min(target_count, round(1.0 / test_fraction)))
    return [np.sort(f) for f in np.array_split(rng.permutation(target_count), folds)]


def _as_stored(angles: np.ndarray) -> np.ndarray:
    """Joint angles at the precision the database keeps them (float32), as float64: learning from
    a data directory's files and from the database then sees the same numbers."""
    return np.asarray(angles, np.float32).astype(np.float64)


def arm_data_from_records(
    arm: Arm,
    demos: list[tuple[np.ndarray, float]],
    targets: list[tuple[np.ndarray, npt.ArrayLike]],
    camera: CameraModel | None = None,
    robot: RobotModel = URDF_MODEL,
) -> ArmData:
    """ArmData from demos ``[(samples (T,5), rate_hz)]`` and targets ``[(J_T (5,), observations (M,4))]``.

    Targets without observations are skipped; ValueError says what is missing.
    """
    sighted = [(joints, np.asarray(obs, float).reshape(-1, 4)) for joints, obs in targets]
    sighted = [(joints, obs) for joints, obs in sighted if len(obs)]
    if not demos:
        raise ValueError(f"no {arm}-arm demonstrations")
    if not sighted:
        raise ValueError(f"no {arm}-arm targets with observations")
    return ArmData(
        arm=arm,
        rates_hz=tuple(float(rate) for _, rate in demos),
        demos=[_as_stored(samples) for samples, _ in demos],
        targets=np.stack([_as_stored(joints) for joints, _ in sighted]),
        observations=np.concatenate([np.asarray(obs, float) for _, obs in sighted]),
        observation_target=np.concatenate([np.full(len(obs), i) for i, (_, obs) in enumerate(sighted)]),
        camera=camera or CameraModel(),
        robot=robot,
    )


def arm_data(data: DataDir, arm: Arm, camera: CameraModel | None = None) -> ArmData:
    """One arm's share of a loaded data directory (rejected demos left out)."""
    return arm_data_from_records(
        arm,
        [(d.samples, d.rate_hz) for d in data.demos if d.arm == arm and d.meta.get("status") != "rejected"],
        [(t.joints, [o.row for o in t.observations]) for t in data.targets if t.arm == arm],
        camera,
    )


def target_marks(data: ArmData) -> np.ndarray:
    """``(K,3)`` where each target's mark is, from its observations through the camera model (the
    mean of their bench points, at the cube top's height)."""
    marks = [
        observation_features(data.observations[data.observation_target == k], "bench", data.camera, data.robot).mean(
            axis=0
        )
        for k in range(len(data.targets))
    ]
    return np.column_stack([np.stack(marks), np.full(len(marks), wb.CUBE_TOP_Z)])


def grasp_offsets(arm: Arm, targets: np.ndarray, marks: np.ndarray, robot: RobotModel = URDF_MODEL) -> np.ndarray:
    """``(K,3)`` from each mark ``(K,3)`` to the grasp point of its taught posture ``(K,5)`` on
    ``robot``: where the teacher puts the hand relative to the mark (ideally nothing)."""
    return arm_fk(arm, targets, robot)[0] - marks


def synthesised_placements(marks: np.ndarray, spacing_m: float) -> np.ndarray:
    """``(P,2)`` points ``spacing_m`` apart inside the hull of the marks ``(K,2+)``, none within
    half a spacing of a mark (those are taught)."""
    from scipy.spatial import Delaunay  # scipy.spatial: only where grasps are synthesised (not in an API process)

    xy = marks[:, :2]
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    grid = np.stack(
        np.meshgrid(*(np.arange(lo[i], hi[i] + 1e-9, spacing_m) for i in range(2)), indexing="ij"), axis=-1
    ).reshape(-1, 2)
    inside = Delaunay(xy).find_simplex(grid, tol=1e-9) >= 0 if np.linalg.matrix_rank(xy - xy.mean(0)) == 2 else []
    grid = grid[inside] if len(inside) else grid[:0]
    far = np.linalg.norm(grid[:, None] - xy[None], axis=2).min(axis=1) > spacing_m / 2
    return grid[far]


@dataclass(frozen=True)
class TaughtStyle:
    """How the teacher grasps, from the taught targets: their marks ``(K,3)``, postures ``(K,5)``,
    grasp offsets ``(K,3)`` and hand poses ``(K,4,4)``."""

    arm: Arm
    marks: np.ndarray
    joints: np.ndarray
    offsets: np.ndarray
    poses: np.ndarray
    robot: RobotModel = URDF_MODEL

    @classmethod
    def of(cls, data: ArmData, targets: np.ndarray) -> TaughtStyle:
        marks = target_marks(data)[targets]
        joints = data.targets[targets]
        offsets = grasp_offsets(data.arm, joints, marks, data.robot)
        return cls(data.arm, marks, joints, offsets, arm_fk(data.arm, joints, data.robot)[1], data.robot)

    def nearest(self, xy: np.ndarray) -> int:
        return int(np.argmin(np.linalg.norm(self.marks[:, :2] - xy, axis=1)))

    def grasp(self, xy: np.ndarray) -> IKResult:
        """Grasp IK for a cube at ``xy`` ``(2,)`` in this style: seeded from the nearest taught J_T,
        reaching the mark plus the teacher's grasp offset and holding the hand as the taught
        postures nearby hold it (their approach and roll axes, blended by inverse distance)."""
        distance = np.linalg.norm(self.marks[:, :2] - xy, axis=1)
        weight = 1.0 / np.maximum(distance, 1e-6) ** 2
        weight /= weight.sum()
        goal = np.array([*xy, wb.CUBE_TOP_Z]) + weight @ self.offsets
        approach, roll = weight @ self.poses[:, :3, 0], weight @ self.poses[:, :3, 2]
        seed = self.joints[self.nearest(xy)]
        return solve_grasp_ik(
            self.arm, goal, approach, roll, seed, approach_tol=SYNTHESIS_APPROACH_TOL, robot=self.robot
        )


def with_synthesised_targets(data: ArmData, held_out: np.ndarray, spacing_m: float) -> ArmData:
    """``data`` plus grasps synthesised on a grid between the training targets (never from the
    held-out ones), so that the generator learns the bench, not a dozen endpoints.

    For each grid point inside the hull of the training marks: J_T by the taught style's grasp IK
    (``TaughtStyle.grasp``), so the demonstrations' grasp style is kept; its observations are the
    nearest taught target's head angles looking at the new mark through the camera model. Points the
    arm cannot reach in that style, or that no head angle sees, are left out.
    """
    if spacing_m <= 0:
        return data
    training = np.setdiff1d(np.arange(len(data.targets)), held_out)
    if len(training) < 3:
        return data
    style = TaughtStyle.of(data, training)
    targets, observations, owners = [data.targets], [data.observations], [data.observation_target]
    next_index = len(data.targets)
    for xy in synthesised_placements(style.marks, spacing_m):
        result = style.grasp(xy)
        if not result.success:
            continue
        heads = data.observations[data.observation_target == training[style.nearest(xy)]][:, 2:]
        seen = views_of_mark(data.camera, xy, heads, data.robot)
        if not len(seen):
            continue
        targets.append(result.q[None])
        observations.append(seen)
        owners.append(np.full(len(seen), next_index))
        next_index += 1
    return replace(
        data,
        targets=np.concatenate(targets),
        observations=np.concatenate(observations),
        observation_target=np.concatenate(owners),
    )


def views_of_mark(camera: CameraModel, xy: np.ndarray, heads: np.ndarray, robot: RobotModel = URDF_MODEL) -> np.ndarray:
    """Observations ``(M',4)`` (Cx, Cy, Hp, Hy) of a mark at ``xy`` ``(2,)`` from head angles
    ``(M,2)`` through ``robot``'s camera, keeping those that see it inside the image."""
    mark = np.array([*xy, wb.CUBE_TOP_Z])
    uv, depth = project(camera, np.tile(mark, (len(heads), 1)), heads[:, 0], heads[:, 1], robot)
    seen = (depth > 0) & np.all((uv > 0.02) & (uv < 0.98), axis=1)
    return np.column_stack([uv[seen], heads[seen]])


def local_templates(data: ArmData, method: TemplateMethod = "mean") -> np.ndarray:
    """``(K,S,5)`` a template per target from its own demonstrations; a target without any (a
    synthesised grasp) borrows the nearest taught one's (nearest J_T). Re-targeting a grasp's own
    template moves it a little; re-targeting one template for the whole bench bends it through the
    bench at the inner columns (the transform scales each joint independently)."""
    owners = data.demo_target()
    own = {
        k: average_template(
            [d for d, o in zip(data.demos, owners, strict=True) if o == k],
            [r for r, o in zip(data.rates_hz, owners, strict=True) if o == k],
            method=method,
        ).mean
        for k in np.unique(owners)
    }
    taught = np.array(sorted(own))
    nearest = taught[np.linalg.norm(data.targets[:, None] - data.targets[taught][None], axis=2).argmin(axis=1)]
    return np.stack([own[int(k)] for k in nearest])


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

    ``augmented``: the transform model re-targets ``template`` (``(S,5)``, or ``(K,S,5)`` one per
    target) to every (J_T,
    observation) × random start. ``original``: the demos themselves (trimmed and resampled to S
    steps), each paired with every observation of the target it grasps — the thesis's baseline.
    """
    features = observation_features(data.observations, mode, data.camera, data.robot)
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
    steps = template.shape[-2]
    demo_target = data.demo_target()
    inputs, trajectories, owners = [], [], []
    for demo, rate, target in zip(data.demos, data.rates_hz, demo_target, strict=True):
        if target in held_out:
            continue
        first, last = motion_span(demo, rate)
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
