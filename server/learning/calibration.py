"""Calibrating the robot from its taught targets: how this Pepper differs from its URDF.

A target record holds the grasp posture J_T (the hand on the mark, as the encoders read it) and
the mark's pixel seen from several head angles. Both say where the mark is: the arm through its
kinematics, the camera through its mount and focal length. On the URDF they disagree by the
robot's deviations; calibration finds the deviations (``RobotModel``) that make them agree, by
robust least squares (scipy) over the deviations and each target's mark position on the cube-top
plane (the bench's height is known; the marks' positions are not assumed).

Parameters the targets cannot tell apart (their standard error, from the geometry of the data,
larger than a third of the deviation a robot can have) are held at zero and reported as such.
Per-target residuals before and after, and leave-one-target-out residuals (each target's hand-to-
mark distance under a calibration fitted without it), are the honest error estimate a lab has
without ground truth.

It assumes the teacher puts the grasp point on the mark's centre (what a target record means); a
systematic grasp offset would be taken for joint offsets.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from server.robot import workbench as wb
from server.robot.camera import CameraModel, pixel_to_plane, project
from server.robot.kinematics import Arm, arm_fk
from server.robot.robot_model import PARAMETERS, URDF_MODEL, RobotModel

PIXEL_SIGMA = 0.5  # px: a mark centroid's detection noise
HAND_SIGMA_M = 0.001  # how exactly a teacher puts the hand on the mark
IDENTIFIABLE_FRACTION = 1 / 3  # a parameter is fitted when the data pin it to this share of its size
MIN_TARGETS_PER_ARM = 4
Z_95 = 1.959964  # the normal distribution's two-sided 95 % point
ROBUST_SCALE = 3.0  # residuals (in σ) beyond which soft-L1 treats them as outliers

if TYPE_CHECKING:
    from scipy.sparse import lil_matrix


def interval95(std: float, held_bias: float) -> float:
    """Half-width of a parameter's 95 % interval: its standard error and the spread that holding the
    others at zero may have moved it by (``held_bias``, an RMS over plausible robots), combined as
    independent errors. Over 20 random robots it holds the truth for 98.9 % of the fitted
    estimates (``python -m bench calibration``)."""
    return Z_95 * float(np.hypot(std, held_bias))


class CalibrationError(ValueError):
    """The targets cannot calibrate the robot (too few, one head angle only, …): says why."""


@dataclass(frozen=True)
class ArmTargets:
    """One arm's taught targets: J_T ``(K,5)``, observations ``(M,4)`` rows (Cx, Cy, Hp, Hy) and
    their owners ``(M,)`` (index into the targets)."""

    arm: Arm
    joints: np.ndarray
    observations: np.ndarray
    owner: np.ndarray
    ids: tuple[int, ...] = ()  # the targets' record ids, for reports (empty: their order)
    # 1: the hand is on the mark (a taught target). 0: it need not be (a run on the robot, whose
    # mark seen before and after the motion tells the camera's mount, and whose hand-to-mark
    # distance is the run's error, not a fact about the robot)
    hand_weight: float = 1.0


@dataclass
class Calibration:
    robot: RobotModel
    free: list[str]  # parameters fitted; the others are held at zero
    std: dict[str, float]  # standard error of each free parameter
    bias: dict[str, float]  # how far holding the others at zero may have moved it (held_bias)
    residuals_before_mm: dict[str, np.ndarray]  # per arm (K,): hand-to-mark distance on the URDF
    residuals_after_mm: dict[str, np.ndarray]  # … on the calibrated robot
    leave_one_out_mm: dict[str, np.ndarray] | None  # … on a calibration fitted without it (None: not run)
    marks: dict[str, np.ndarray]  # per arm (K,2): the marks' bench positions the fit found
    pixel_rms: float  # image residual after the fit (px)
    targets: dict[str, tuple[int, ...]] = field(default_factory=dict)
    # per arm, the robot runs fitted with the targets: their ids and hand-to-mark (mm) on the fit
    runs: dict[str, tuple[tuple[int, ...], np.ndarray]] = field(default_factory=dict)

    def interval(self, name: str) -> float | None:
        """Half-width of a fitted parameter's 95 % interval (None: held)."""
        return interval95(self.std[name], self.bias[name]) if name in self.free else None

    def summary(self) -> dict:
        """JSON-ready: the parameters with estimate and uncertainty, the residuals per arm."""

        def stats(values: np.ndarray) -> dict:
            return {"median_mm": float(np.median(values)), "p90_mm": float(np.percentile(values, 90))}

        loo = self.leave_one_out_mm
        return {
            "parameters": [
                {
                    "name": p.name,
                    "group": p.group,
                    "unit": p.unit,
                    "description": p.description,
                    "estimate": self.robot.value(p.name),
                    "std": self.std.get(p.name),
                    "held_bias": self.bias.get(p.name),
                    "interval95": self.interval(p.name),
                    "fitted": p.name in self.free,
                }
                for p in PARAMETERS
            ],
            "held": [p.name for p in PARAMETERS if p.name not in self.free],
            "pixel_rms": self.pixel_rms,
            "arms": {
                arm: {
                    "targets": list(self.targets.get(arm, ())),
                    "marks_xy": self.marks[arm].round(5).tolist(),
                    "before_mm": self.residuals_before_mm[arm].round(3).tolist(),
                    "after_mm": self.residuals_after_mm[arm].round(3).tolist(),
                    "leave_one_out_mm": None if loo is None else loo[arm].round(3).tolist(),
                    "before": stats(self.residuals_before_mm[arm]),
                    "after": stats(self.residuals_after_mm[arm]),
                    "leave_one_out": None if loo is None else stats(loo[arm]),
                }
                for arm in self.residuals_before_mm
            },
            "runs": {
                arm: {"ids": list(ids), "after_mm": after.round(3).tolist(), "after": stats(after)}
                for arm, (ids, after) in self.runs.items()
            },
        }


def _check(sets: list[ArmTargets]) -> None:
    if not sets:
        raise CalibrationError("no target records to calibrate from")
    for s in sets:
        if len(s.joints) < MIN_TARGETS_PER_ARM:
            raise CalibrationError(
                f"{s.arm} arm: {len(s.joints)} targets; calibration needs at least {MIN_TARGETS_PER_ARM} per arm"
            )
        if not np.all(np.isfinite(s.joints)) or not np.all(np.isfinite(s.observations)):
            raise CalibrationError(f"{s.arm} arm: target records with values that are not finite numbers")
        for k in range(len(s.joints)):
            heads = s.observations[s.owner == k][:, 2:]
            if len(heads) == 0:
                raise CalibrationError(f"{s.arm} arm, target {_name(s, k)}: no observations")
        distinct = len(np.unique(np.round(s.observations[:, 2:], 3), axis=0))
        if distinct < 2:
            raise CalibrationError(
                f"{s.arm} arm: every observation is from one head angle; the camera mount needs the mark "
                "seen from several (move the head between captures)"
            )


def _name(s: ArmTargets, k: int) -> str:
    return str(s.ids[k]) if s.ids else str(k)


class CalibrationProblem:
    """The stacked unknowns: the free deviations (scaled by their sizes), then every target's mark
    (x, y). Residuals: image (px / PIXEL_SIGMA) and hand − mark (m / HAND_SIGMA_M)."""

    def __init__(self, sets: list[ArmTargets], camera: CameraModel, free: list[str]) -> None:
        self.sets, self.camera, self.free = sets, camera, free
        names = [p.name for p in PARAMETERS]
        self.free_index = np.array([names.index(n) for n in free], int)
        self.scale = np.array([PARAMETERS[i].size for i in self.free_index])
        self.mark_start = [len(free) + 2 * sum(len(t.joints) for t in sets[:i]) for i in range(len(sets))]
        self.size = len(free) + 2 * sum(len(t.joints) for t in sets)

    def robot(self, x: np.ndarray) -> RobotModel:
        vector = np.zeros(len(PARAMETERS))
        vector[self.free_index] = x[: len(self.free)] * self.scale
        return RobotModel.from_vector(vector)

    def marks(self, x: np.ndarray, i: int) -> np.ndarray:
        k = len(self.sets[i].joints)
        return x[self.mark_start[i] : self.mark_start[i] + 2 * k].reshape(k, 2)

    def residuals(self, x: np.ndarray) -> np.ndarray:
        robot = self.robot(x)
        parts = []
        for i, s in enumerate(self.sets):
            xy = self.marks(x, i)
            marks = np.column_stack([xy, np.full(len(xy), wb.CUBE_TOP_Z)])
            uv, _ = project(self.camera, marks[s.owner], s.observations[:, 2], s.observations[:, 3], robot)
            pixels = (uv - s.observations[:, :2]) * np.array([self.camera.width, self.camera.height])
            parts.append(pixels.ravel() / PIXEL_SIGMA)
            hand = arm_fk(s.arm, s.joints, robot)[0]
            parts.append(s.hand_weight * (hand - marks).ravel() / HAND_SIGMA_M)
        return np.concatenate(parts)

    def sparsity(self) -> lil_matrix:
        """Which unknowns each residual depends on: deviations all, a mark only its own rows."""
        from scipy.sparse import lil_matrix  # where a calibration is fitted (not in an API process)

        rows = sum(2 * len(s.observations) + 3 * len(s.joints) for s in self.sets)
        pattern = lil_matrix((rows, self.size), dtype=int)
        pattern[:, : len(self.free)] = 1
        row = 0
        for i, s in enumerate(self.sets):
            for m in range(len(s.observations)):
                col = self.mark_start[i] + 2 * int(s.owner[m])
                pattern[row : row + 2, col : col + 2] = 1
                row += 2
            for k in range(len(s.joints)):
                col = self.mark_start[i] + 2 * k
                pattern[row : row + 3, col : col + 2] = 1
                row += 3
        return pattern

    def start(self, robot: RobotModel = URDF_MODEL) -> np.ndarray:
        """Deviations from ``robot``, marks where the camera (on ``robot``) sees them."""
        x = np.zeros(self.size)
        x[: len(self.free)] = robot.vector[self.free_index] / self.scale
        for i, s in enumerate(self.sets):
            x[self.mark_start[i] : self.mark_start[i] + 2 * len(s.joints)] = camera_marks(s, self.camera, robot).ravel()
        return x

    def solve(self, x0: np.ndarray) -> np.ndarray:
        from scipy.optimize import least_squares  # where a calibration is fitted (not in an API process)

        fit = least_squares(
            self.residuals,
            x0,
            jac_sparsity=self.sparsity(),
            loss="soft_l1",
            f_scale=ROBUST_SCALE,
            x_scale="jac",
            xtol=1e-10,
            ftol=1e-10,
        )
        return fit.x

    def jacobian(self, x: np.ndarray, step: float = 1e-6) -> np.ndarray:
        base = self.residuals(x)
        columns = []
        for j in range(self.size):
            shifted = x.copy()
            shifted[j] += step
            columns.append((self.residuals(shifted) - base) / step)
        return np.stack(columns, axis=1)

    def free_std(self, x: np.ndarray, noise_scale: float = 1.0) -> np.ndarray:
        """Standard errors of the free deviations (in their units), the marks marginalised out."""
        jac = self.jacobian(x)
        covariance = np.linalg.pinv(jac.T @ jac, rcond=1e-12) * noise_scale**2
        return np.sqrt(np.maximum(np.diag(covariance)[: len(self.free)], 0.0)) * self.scale


def held_bias(sets: list[ArmTargets], camera: CameraModel, free: list[str], robot: RobotModel) -> dict[str, float]:
    """Per free parameter, how far holding the others at zero may have moved its estimate: the
    fit's sensitivity to each held parameter times that parameter's spread on real robots
    (uniform within ±size, so size/√3), combined in quadrature. A parameter that absorbs a held
    one is a combination, not the physical offset; this says by how much."""
    groups = {"camera", *(s.arm for s in sets)}
    held = [p.name for p in PARAMETERS if p.group in groups and p.name not in free]
    if not held:
        return dict.fromkeys(free, 0.0)
    everything = CalibrationProblem(sets, camera, [*free, *held])
    jac = everything.jacobian(everything.start(robot))
    columns = np.r_[0 : len(free), len(free) + len(held) : everything.size]  # free deviations, then marks
    fitted, pushed = jac[:, columns], jac[:, len(free) : len(free) + len(held)]
    sensitivity = -np.linalg.pinv(fitted, rcond=1e-10) @ pushed  # (free+marks, held), scaled units
    spread = 1 / np.sqrt(3)  # a held deviation's spread in units of its size
    size = {p.name: p.size for p in PARAMETERS}
    bias = np.sqrt((sensitivity[: len(free)] ** 2).sum(axis=1)) * spread * np.array([size[n] for n in free])
    return dict(zip(free, bias.tolist(), strict=True))


def camera_marks(s: ArmTargets, camera: CameraModel, robot: RobotModel) -> np.ndarray:
    """``(K,2)`` each target's mark on the cube-top plane as ``robot``'s camera sees it (the mean
    over its observations)."""
    points, _ = pixel_to_plane(
        camera, s.observations[:, :2], s.observations[:, 2], s.observations[:, 3], wb.CUBE_TOP_Z, robot
    )
    return np.stack([np.nanmean(points[s.owner == k, :2], axis=0) for k in range(len(s.joints))])


def hand_to_mark_mm(s: ArmTargets, camera: CameraModel, robot: RobotModel) -> np.ndarray:
    """``(K,)`` distance from each taught grasp point to where the camera sees its mark, on ``robot``."""
    hand = arm_fk(s.arm, s.joints, robot)[0]
    xy = camera_marks(s, camera, robot)
    return 1000.0 * np.linalg.norm(hand - np.column_stack([xy, np.full(len(xy), wb.CUBE_TOP_Z)]), axis=1)


def identifiable(sets: list[ArmTargets], camera: CameraModel) -> list[str]:
    """The parameters these targets can fit (the rest are held at zero), from the data's geometry
    alone under the assumed noise. Parameters of an arm without targets are held. The least
    determined is held in turn until all that remain are pinned to ``IDENTIFIABLE_FRACTION`` of
    their size."""
    groups = {"camera", *(s.arm for s in sets)}
    free = [p.name for p in PARAMETERS if p.group in groups]
    size = {p.name: p.size for p in PARAMETERS}
    while free:
        problem = CalibrationProblem(sets, camera, free)
        ratio = dict(zip(free, problem.free_std(problem.start()) / [size[n] for n in free], strict=True))
        worst = max(ratio, key=ratio.__getitem__)
        if ratio[worst] <= IDENTIFIABLE_FRACTION:
            break
        free.remove(worst)
    return free


def calibrate(
    sets: list[ArmTargets],
    camera: CameraModel | None = None,
    leave_one_out: bool = True,
    runs: list[ArmTargets] | None = None,
) -> Calibration:
    """Fit the robot's deviations from its taught targets (``ArmTargets`` of one or both arms)
    and the marks robot runs saw (``runs``: per arm, each run's mark seen before and after its
    motion, with ``hand_weight`` 0)."""
    camera = camera or CameraModel()
    _check(sets)
    runs = [r for r in runs or [] if len(r.joints)]
    if any(r.hand_weight != 0 for r in runs):
        raise CalibrationError("a robot run's hand need not be on the mark: runs are fitted with hand_weight 0")
    everything = [*sets, *runs]
    free = identifiable(everything, camera)
    problem = CalibrationProblem(everything, camera, free)
    x = problem.solve(problem.start())
    robot = problem.robot(x)
    residual = problem.residuals(x)
    dof = max(1, len(residual) - problem.size)
    noise_scale = float(np.sqrt(np.sum(residual**2) / dof))
    std = dict(zip(free, problem.free_std(x, noise_scale).tolist(), strict=True))
    image_rows = sum(2 * len(s.observations) for s in everything)
    pixel_rms = float(
        np.sqrt(np.mean(np.concatenate(_image_parts(problem, residual)) ** 2)) * PIXEL_SIGMA if image_rows else 0.0
    )
    loo: dict[str, np.ndarray] | None = None
    if leave_one_out:
        loo = {s.arm: _leave_one_out(sets, i, camera, free, robot, runs) for i, s in enumerate(sets)}
    return Calibration(
        robot=robot,
        free=free,
        std=std,
        bias=held_bias(everything, camera, free, robot),
        residuals_before_mm={s.arm: hand_to_mark_mm(s, camera, URDF_MODEL) for s in sets},
        residuals_after_mm={s.arm: hand_to_mark_mm(s, camera, robot) for s in sets},
        leave_one_out_mm=loo,
        marks={s.arm: problem.marks(x, i) for i, s in enumerate(sets)},
        pixel_rms=pixel_rms,
        targets={s.arm: s.ids for s in sets},
        runs={
            r.arm: (r.ids, _hand_to_fitted_mark_mm(r, problem.marks(x, len(sets) + i), robot))
            for i, r in enumerate(runs)
        },
    )


def _hand_to_fitted_mark_mm(s: ArmTargets, marks_xy: np.ndarray, robot: RobotModel) -> np.ndarray:
    """``(K,)`` each record's grasp point to its mark where the fit put it (for a run: its error)."""
    hand = arm_fk(s.arm, s.joints, robot)[0]
    marks = np.column_stack([marks_xy, np.full(len(marks_xy), wb.CUBE_TOP_Z)])
    return 1000.0 * np.linalg.norm(hand - marks, axis=1)


def _image_parts(problem: CalibrationProblem, residual: np.ndarray) -> list[np.ndarray]:
    parts, row = [], 0
    for s in problem.sets:
        parts.append(residual[row : row + 2 * len(s.observations)])
        row += 2 * len(s.observations) + 3 * len(s.joints)
    return parts


def _leave_one_out(
    sets: list[ArmTargets], i: int, camera: CameraModel, free: list[str], fitted: RobotModel, runs: list[ArmTargets]
) -> np.ndarray:
    """``(K,)`` for each target of ``sets[i]``: its hand-to-mark distance on a calibration fitted
    without it (started from the full fit, so each refit is a few iterations)."""
    s = sets[i]
    out = np.empty(len(s.joints))
    for k in range(len(s.joints)):
        keep = np.flatnonzero(np.arange(len(s.joints)) != k)
        rows = np.isin(s.owner, keep)
        remap = np.full(len(s.joints), -1)
        remap[keep] = np.arange(len(keep))
        without = ArmTargets(s.arm, s.joints[keep], s.observations[rows], remap[s.owner[rows]])
        problem = CalibrationProblem([*sets[:i], without, *sets[i + 1 :], *runs], camera, free)
        robot = problem.robot(problem.solve(problem.start(fitted)))
        seen = s.owner == k
        alone = ArmTargets(s.arm, s.joints[k : k + 1], s.observations[seen], np.zeros(int(seen.sum()), int))
        out[k] = hand_to_mark_mm(alone, camera, robot)[0]
    return out
