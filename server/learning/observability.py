"""What the taught targets can tell about the robot, and what to teach so they tell more.

Calibration holds at zero every parameter the targets pin to less than a third of its size. For a
lab that is a list of names; this module says, per arm and for the camera, which parameters the
data determine (with their 95 % interval), which they cannot and why (it does not move the grasp
point; it moves it as a fitted one does; the taught postures barely move its joint; the head
angles span too little), and where one more target (or which head angles) would determine it best:
each candidate is added to the data as the camera and arm would record it on the calibrated
robot, and the held parameter's standard error recomputed from the data's geometry alone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.learning.calibration import IDENTIFIABLE_FRACTION, ArmTargets, CalibrationProblem
from server.robot import workbench as wb
from server.robot.camera import CameraModel, project
from server.robot.kinematics import arm_fk, head_limits, solve_grasp_ik
from server.robot.robot_model import PARAMETERS, RobotModel

NO_EFFECT_MM = 0.05  # a deviation of full size moving the grasp point less than this does not matter
CONFOUNDED = 0.9  # |correlation| with a fitted parameter beyond which the two are told apart badly
CANDIDATES = 10  # candidate placements tried per arm (each costs one Jacobian of the whole fit)
VIEWS = (-0.25, -0.1, 0.0, 0.1, 0.25)  # head yaw offsets (rad) of a candidate's views from the aim
_SIZE = {p.name: p for p in PARAMETERS}


@dataclass(frozen=True)
class Candidate:
    """One more target to teach: the mark at ``xy`` ``(2,)`` grasped with ``joints`` ``(5,)``,
    seen in ``views`` ``(V,4)`` rows (Cx, Cy, Hp, Hy)."""

    arm: str
    xy: np.ndarray
    joints: np.ndarray
    views: np.ndarray

    def added_to(self, sets: list[ArmTargets]) -> list[ArmTargets]:
        out = []
        for s in sets:
            if s.arm != self.arm:
                out.append(s)
                continue
            k = len(s.joints)
            out.append(
                ArmTargets(
                    s.arm,
                    np.vstack([s.joints, self.joints]),
                    np.vstack([s.observations, self.views]),
                    np.concatenate([s.owner, np.full(len(self.views), k)]),
                    s.ids,
                )
            )
        return out


def observability(
    sets: list[ArmTargets], camera: CameraModel, free: list[str], robot: RobotModel, marks: dict[str, np.ndarray]
) -> dict[str, list[dict]]:
    """Per group (each taught arm, and the camera): every parameter, determined or not, and for
    those that are not, why and the best target to add. ``marks`` per arm ``(K,2)``: the taught
    marks' bench points (from the fit)."""
    groups = [s.arm for s in sets] + ["camera"]
    held = [p.name for p in PARAMETERS if p.group in groups and p.name not in free]
    report: dict[str, list[dict]] = {group: [] for group in groups}
    if not held:
        for name in free:
            report[_SIZE[name].group].append({"name": name, "determined": True})
        return report
    everything = CalibrationProblem(sets, camera, [*free, *held])
    x = everything.start(robot)
    jac = everything.jacobian(x)
    covariance = np.linalg.pinv(jac.T @ jac, rcond=1e-12)[: len(free) + len(held), : len(free) + len(held)]
    std = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    names = [*free, *held]
    candidates = [c for s in sets for c in _candidates(s, camera, robot, marks[s.arm])]
    after = [_held_std_after(sets, camera, free, held, robot, c) for c in candidates]  # each (H,)
    for name in free:
        report[_SIZE[name].group].append({"name": name, "determined": True})
    for i, name in enumerate(names[len(free) :], start=len(free)):
        parameter = _SIZE[name]
        entry: dict = {
            "name": name,
            "determined": False,
            "std_now": float(std[i] * parameter.size),
            "why": _why(name, i, names, covariance, std, sets, robot),
        }
        h = i - len(free)
        mine = [k for k, c in enumerate(candidates) if parameter.group in ("camera", c.arm)]
        if mine:
            k = min(mine, key=lambda k: after[k][h])
            candidate, std_after = candidates[k], float(after[k][h])
            entry["add"] = {
                "arm": candidate.arm,
                "x": round(float(candidate.xy[0]), 3),
                "y": round(float(candidate.xy[1]), 3),
                "head_yaw": [
                    round(float(candidate.views[:, 3].min()), 2),
                    round(float(candidate.views[:, 3].max()), 2),
                ],
                "head_pitch": round(float(candidate.views[0, 2]), 2),
                "std_after": std_after,
                "determined_after": std_after <= IDENTIFIABLE_FRACTION * parameter.size,
            }
        report[parameter.group].append(entry)
    return report


def _why(
    name: str,
    i: int,
    names: list[str],
    covariance: np.ndarray,
    std: np.ndarray,
    sets: list[ArmTargets],
    robot: RobotModel,
) -> str:
    """Why the data cannot pin ``name`` (index ``i`` of ``names``), in a lab's words."""
    parameter = _SIZE[name]
    pinned = (
        f"the targets pin it to ±{std[i] * parameter.size:.3g} {parameter.unit}, more than a third of the "
        f"±{parameter.size:g} a robot can have"
    )
    if parameter.group != "camera":
        s = next(t for t in sets if t.arm == parameter.group)
        moved = _grasp_point_motion_mm(s, name, robot)
        if moved < NO_EFFECT_MM:
            return (
                f"it does not move the grasp point at any taught posture (≤ {moved:.2f} mm at full size): "
                "no target of this grasp style can determine it, and reaching the mark does not depend on it"
            )
        pinned += f"; a deviation that large moves the grasp point by up to {moved:.1f} mm at the taught postures"
        joint = _joint_index(name)
        if joint is not None:
            span = float(np.ptp(s.joints[:, joint]))
            if span < 0.15:
                pinned += f"; the taught postures move this joint over {span:.2f} rad only (one grasp style)"
    correlation = covariance[i] / np.maximum(std * std[i], 1e-30)
    correlation[i] = 0.0
    j = int(np.argmax(np.abs(correlation[: len(names)])))
    if abs(correlation[j]) >= CONFOUNDED:
        pinned += (
            f"; at these targets it moves the hand (or the image) as {names[j]} does "
            f"(correlation {correlation[j]:+.2f})"
        )
    if parameter.group == "camera":
        views = np.concatenate([t.observations for t in sets])
        pinned += f"; the views span head pitch {np.ptp(views[:, 2]):.2f} rad and yaw {np.ptp(views[:, 3]):.2f} rad"
    return pinned


def _joint_index(name: str) -> int | None:
    joints = ("ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll", "WristYaw")
    return joints.index(name[1:]) if name[1:] in joints else None


def _grasp_point_motion_mm(s: ArmTargets, name: str, robot: RobotModel) -> float:
    """How far (mm, the largest over the taught postures) a full-size deviation of ``name`` moves
    the grasp point."""
    shifted = robot.vector
    shifted[[p.name for p in PARAMETERS].index(name)] += _SIZE[name].size
    here = arm_fk(s.arm, s.joints, robot)[0]
    there = arm_fk(s.arm, s.joints, RobotModel.from_vector(shifted))[0]
    return float(1000 * np.linalg.norm(there - here, axis=1).max())


def _candidates(s: ArmTargets, camera: CameraModel, robot: RobotModel, taught_xy: np.ndarray) -> list[Candidate]:
    """Up to ``CANDIDATES`` placements on the arm's side of the bench that the arm reaches in the
    grasp style, away from every taught mark, spread out (farthest first), each with its views."""
    xs = np.arange(wb.GRID_ROWS_X[0] - wb.GRID_SPACING / 2, 0.33, wb.GRID_SPACING / 2)
    ys = np.arange(wb.BENCH_Y_RANGE[0], wb.BENCH_Y_RANGE[1] + 1e-9, wb.GRID_SPACING / 2)
    grid = np.array([(x, y) for x in xs for y in ys])
    grid = grid[wb.on_arm_side(grid, s.arm)]
    away = np.min(np.linalg.norm(grid[:, None] - taught_xy[None], axis=2), axis=1)
    grid, away = grid[away >= wb.GRID_SPACING / 2 - 1e-9], away[away >= wb.GRID_SPACING / 2 - 1e-9]
    approach, hand_up = wb.grasp_style(s.arm)
    lower, upper = head_limits()
    out: list[Candidate] = []
    for xy in grid[np.argsort(-away)]:
        if len(out) == CANDIDATES:
            break
        nearest = s.joints[np.argmin(np.linalg.norm(taught_xy - xy, axis=1))]
        goal = wb.mark_centre(xy)
        solved = solve_grasp_ik(s.arm, goal, approach, hand_up, nearest, approach_tol=0.35, robot=robot)
        if not solved.success:
            continue
        aim = float(np.arctan2(xy[1], xy[0] + 0.038))
        pitch = float(np.median(s.observations[:, 2]))
        views = []
        for offset in VIEWS:
            yaw = float(np.clip(aim + offset, lower[1], upper[1]))
            uv, depth = project(camera, goal[None], pitch, yaw, robot)
            if depth[0] > 0 and np.all((uv[0] > 0.05) & (uv[0] < 0.95)):
                views.append([*uv[0], pitch, yaw])
        if len(views) >= 2:
            out.append(Candidate(s.arm, xy, solved.q, np.array(views)))
    return out


def _held_std_after(
    sets: list[ArmTargets],
    camera: CameraModel,
    free: list[str],
    held: list[str],
    robot: RobotModel,
    candidate: Candidate,
) -> np.ndarray:
    """``(H,)`` each held parameter's standard error (its unit) were ``candidate`` taught too."""
    problem = CalibrationProblem(candidate.added_to(sets), camera, [*free, *held])
    return problem.free_std(problem.start(robot))[len(free) :]
