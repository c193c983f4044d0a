"""Final-posture refinement: the generator's last posture pulled onto the mark the camera sees.

The camera gives the mark's position on the bench (pixel ray met with the cube-top plane); the
teacher's grasp offset (where taught grasp points sit relative to their marks) says where the hand
goes relative to it. A few damped-least-squares steps move the final posture's grasp point there,
holding the hand's orientation, and the change is blended into the trajectory with a weight that
rises smoothly from 0 at the start to 1 at the end, so the motion keeps the generator's shape.

Both steps use the planner's model of the robot (the URDF, or a calibration of it), which is not
the robot. At a taught placement the taught J_T is right on the real robot whatever the model
says, so refinement keeps it: the model's error at each taught placement (taught J_T minus what
refinement solves there) is added back, fully within ``KEEP_FULL_M`` of the placement (where the
model's camera, itself off, may put a new view of the same cube) and fading out smoothly by
``KEEP_RADIUS_M``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from server.robot import workbench as wb
from server.robot.kinematics import Arm, arm_fk, arm_limits, solve_grasp_ik
from server.robot.robot_model import URDF_MODEL, RobotModel

REFINE_ITERATIONS = 60
# The grasp IK's default damping keeps its steps short from seeds far off; refinement starts a few
# millimetres from its goal, where that damping only slows the last steps (a third more of them).
REFINE_DAMPING = 0.005
KEEP_FULL_M = 0.01  # a camera a degree or two off sees the same cube this far apart from other head angles
KEEP_RADIUS_M = 0.03  # a taught grasp's correction reaches a little past halfway to the next (5 cm grid)


@dataclass(frozen=True)
class TaughtCorrections:
    """Where grasps were taught ``marks_xy`` ``(K,2)`` (seen through the model's camera) and the
    joint correction ``(K,5)`` that turns the model's refined posture there into the taught J_T."""

    marks_xy: np.ndarray
    corrections: np.ndarray

    def at(self, xy: np.ndarray) -> np.ndarray:
        """``(5,)`` the correction for a mark at ``xy`` ``(2,)``: each taught one's, weighted by a
        smoothstep of its distance (1 up to KEEP_FULL_M, 0 beyond KEEP_RADIUS_M); weights that add
        up to more than 1 are normalised."""
        apart = self.marks_xy - np.asarray(xy, float)
        distance = np.sqrt((apart * apart).sum(axis=1))
        nearness = (KEEP_RADIUS_M - distance) / (KEEP_RADIUS_M - KEEP_FULL_M)
        weight = smoothstep(np.minimum(np.maximum(nearness, 0.0), 1.0))  # np.clip: 3.5× as long on 9 marks
        return weight @ self.corrections / max(1.0, float(weight.sum()))


def smoothstep(t: np.ndarray) -> np.ndarray:
    """``t`` in 0..1 → 3t² − 2t³: no jump in value or slope at either end."""
    return t * t * (3 - 2 * t)


@lru_cache(maxsize=16)  # a generator's few trajectory lengths, not one per input
def blend_weights(steps: int) -> np.ndarray:
    """``(S,)`` smoothstep from 0 to 1: no jump at either end (read-only: kept per length)."""
    weights = smoothstep(np.linspace(0.0, 1.0, steps))
    weights.flags.writeable = False
    return weights


def refined_final(
    arm: Arm, final: np.ndarray, bench_xy: np.ndarray, offset: np.ndarray, robot: RobotModel = URDF_MODEL
) -> np.ndarray:
    """``(5,)`` the posture near ``final`` whose grasp point (on ``robot``) is at the mark seen at
    ``bench_xy`` ``(2,)`` plus ``offset`` ``(3,)``, the hand held as in ``final``."""
    _, pose = arm_fk(arm, final[None], robot)
    goal = np.array([bench_xy[0], bench_xy[1], wb.CUBE_TOP_Z]) + offset
    return solve_grasp_ik(
        arm,
        goal,
        pose[0, :3, 0],
        pose[0, :3, 2],
        final,
        damping=REFINE_DAMPING,
        max_iter=REFINE_ITERATIONS,
        robot=robot,
    ).q


def taught_corrections(
    arm: Arm, joints: np.ndarray, marks_xy: np.ndarray, offset: np.ndarray, robot: RobotModel = URDF_MODEL
) -> TaughtCorrections:
    """The corrections for taught postures ``joints`` ``(K,5)`` at marks ``marks_xy`` ``(K,2)``."""
    joints = np.asarray(joints, float)
    solved = np.stack([refined_final(arm, q, xy, offset, robot) for q, xy in zip(joints, marks_xy, strict=True)])
    return TaughtCorrections(np.asarray(marks_xy, float), joints - solved)


def refine_trajectory(
    arm: Arm,
    trajectory: np.ndarray,
    bench_xy: np.ndarray,
    offset: np.ndarray,
    robot: RobotModel = URDF_MODEL,
    taught: TaughtCorrections | None = None,
) -> np.ndarray:
    """``trajectory`` ``(S,5)`` whose last posture puts the grasp point at the mark seen at
    ``bench_xy`` ``(2,)`` plus the grasp ``offset`` ``(3,)`` (and, near a taught placement, its
    taught correction); same shape, inside the joint limits."""
    trajectory = np.asarray(trajectory, float)
    final = trajectory[-1]
    target = refined_final(arm, final, bench_xy, offset, robot)
    if taught is not None:
        target = target + taught.at(bench_xy)
    lower, upper = arm_limits(arm)
    refined = trajectory + blend_weights(len(trajectory))[:, None] * (target - final)
    return np.minimum(np.maximum(refined, lower), upper)
