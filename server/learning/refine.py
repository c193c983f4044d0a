"""Final-posture refinement: the generator's last posture pulled onto the mark the camera sees.

The camera gives the mark's position on the bench (pixel ray met with the cube-top plane); the
teacher's grasp offset (where taught grasp points sit relative to their marks) says where the hand
goes relative to it. A few damped-least-squares steps move the final posture's grasp point there,
holding the hand's orientation, and the change is blended into the trajectory with a weight that
rises smoothly from 0 at the start to 1 at the end, so the motion keeps the generator's shape.
"""

from __future__ import annotations

import numpy as np

from server.robot import workbench as wb
from server.robot.kinematics import Arm, arm_fk, arm_limits, solve_grasp_ik

REFINE_ITERATIONS = 60


def blend_weights(steps: int) -> np.ndarray:
    """``(S,)`` smoothstep from 0 to 1: no jump at either end."""
    t = np.linspace(0.0, 1.0, steps)
    return t * t * (3 - 2 * t)


def refine_trajectory(arm: Arm, trajectory: np.ndarray, bench_xy: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """``trajectory`` ``(S,5)`` whose last posture puts the grasp point at the mark seen at
    ``bench_xy`` ``(2,)`` plus the grasp ``offset`` ``(3,)``; same shape, inside the joint limits."""
    trajectory = np.asarray(trajectory, float)
    final = trajectory[-1]
    _, pose = arm_fk(arm, final[None])
    goal = np.array([bench_xy[0], bench_xy[1], wb.CUBE_TOP_Z]) + offset
    result = solve_grasp_ik(arm, goal, pose[0, :3, 0], pose[0, :3, 2], final, max_iter=REFINE_ITERATIONS)
    lower, upper = arm_limits(arm)
    refined = trajectory + blend_weights(len(trajectory))[:, None] * (result.q - final)
    return np.clip(refined, lower, upper)
