"""The thesis's workbench: a black bench in front of Pepper, a cube with a red mark, 24 placements.

Every position here is in the torso frame (x forward, y left, z up; the torso is TORSO_HEIGHT
above the floor), the frame the kinematics and the camera model work in.
"""

from __future__ import annotations

import numpy as np

from server.robot.kinematics import TORSO_HEIGHT, Arm

BENCH_HEIGHT = 0.83  # bench top above the floor (thesis)
BENCH_TOP_Z = BENCH_HEIGHT - TORSO_HEIGHT
# The front edge clears the hanging hands (x ≤ 0.15 m at rest) and the nearest cubes (x ≥ 0.19 m).
BENCH_X_RANGE = (0.18, 0.62)
BENCH_Y_RANGE = (-0.45, 0.45)
BENCH_THICKNESS = 0.03

CUBE_SIZE = 0.035  # thesis: a 3.5 cm cube
MARK_SIZE = 0.02  # the red square on the cube's top face
CUBE_TOP_Z = BENCH_TOP_Z + CUBE_SIZE

GRID_SPACING = 0.05  # thesis: 24 placements, 5 cm apart
# Pepper's arms reach the bench's height only in a band about 0.20-0.33 m ahead of the torso
# (5-joint arm, elbow roll at most 90°, shoulders 9 cm above the bench). Two rows 5 cm apart fit
# that band with margin for one grasp style everywhere; twelve columns 5 cm apart give each arm
# six on its own side, so 12 targets per arm, as in the thesis.
GRID_ROWS_X = (0.21, 0.26)
GRID_COLUMNS_Y = tuple(round(GRID_SPACING * (i - 5.5), 3) for i in range(12))
PLACEMENTS = np.array([(x, y) for x in GRID_ROWS_X for y in GRID_COLUMNS_Y])  # (24, 2)

# One grasp style everywhere, as a human teacher keeps it: the hand held level, pointing forward
# and about 36° toward the body's midline, palm down (its z axis up). Mirrored for the right arm.
LEFT_APPROACH = np.array([0.8, -0.58, 0.0]) / np.linalg.norm([0.8, -0.58, 0.0])
HAND_UP = np.array([0.0, 0.0, 1.0])


def arm_for_side(y: float) -> Arm:
    """The arm on the cube's side of the body: left for y > 0."""
    return "left" if y > 0 else "right"


def on_arm_side(xy: np.ndarray, arm: Arm) -> np.ndarray:
    """``(N,)`` which of the bench points ``xy`` ``(N,2+)`` are on ``arm``'s side (``arm_for_side``)."""
    return np.array([arm_for_side(y) == arm for y in np.asarray(xy)[:, 1]], bool)


def side_placements(arm: Arm) -> list[int]:
    """The indices of the grid placements on ``arm``'s side."""
    return np.flatnonzero(on_arm_side(PLACEMENTS, arm)).tolist()


def grasp_style(arm: Arm) -> tuple[np.ndarray, np.ndarray]:
    """Approach direction and hand-up reference ``(3,), (3,)`` of the grasp style for ``arm``."""
    mirror = np.array([1.0, 1.0 if arm == "left" else -1.0, 1.0])
    return LEFT_APPROACH * mirror, HAND_UP


def mark_centre(cube_xy: np.ndarray) -> np.ndarray:
    """Centre of the red mark ``(3,)`` for a cube at ``cube_xy`` ``(2,)``: the grasp target."""
    return np.array([cube_xy[0], cube_xy[1], CUBE_TOP_Z])
