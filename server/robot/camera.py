"""Pinhole model of Pepper's mouth camera (CameraBottom), whose pose follows the head joints.

Image coordinates are continuous: pixel (i, j) covers u ∈ [i, i+1), v ∈ [j, j+1), u to the right
and v down from the top-left corner. Normalised coordinates (the thesis's Cx, Cy) are u / width
and v / height.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from numba import njit

from server.robot.kinematics import chain_fk, head_chain
from server.robot.robot_model import URDF_MODEL, RobotModel

Angles = float | npt.ArrayLike  # radians: one angle, or one per row

RESOLUTIONS = {"320x240": (320, 240), "640x480": (640, 480)}
VERTICAL_FOV_DEG = 43.7  # spec sheet; with square pixels at 4:3 the horizontal FOV is 56.25°


@dataclass(frozen=True)
class CameraModel:
    width: int = 320
    height: int = 240
    vertical_fov_deg: float = VERTICAL_FOV_DEG

    @property
    def focal_px(self) -> float:
        """Focal length in pixels, the same along both axes (square pixels, like the renderer)."""
        return (self.height / 2) / math.tan(math.radians(self.vertical_fov_deg) / 2)

    @property
    def horizontal_fov_deg(self) -> float:
        return float(np.degrees(2 * np.arctan((self.width / 2) / self.focal_px)))


def camera_pose(head_pitch: Angles, head_yaw: Angles, robot: RobotModel = URDF_MODEL) -> tuple[np.ndarray, np.ndarray]:
    """Optical-frame origin ``(N,3)`` and rotation ``(N,3,3)`` in the torso frame.

    head_pitch, head_yaw: ``(N,)`` or scalars, radians. The optical frame has z forward along the
    viewing ray, x to the image's right and y down. ``robot``: whose camera mount.
    """
    angles = np.empty((*np.broadcast(head_yaw, head_pitch).shape, 2))  # the head chain's order: yaw, pitch
    angles[..., 0], angles[..., 1] = head_yaw, head_pitch
    return chain_fk(head_chain(robot), angles.reshape(-1, 2))


def project(
    model: CameraModel, points: np.ndarray, head_pitch: Angles, head_yaw: Angles, robot: RobotModel = URDF_MODEL
) -> tuple[np.ndarray, np.ndarray]:
    """Torso-frame points ``(N,3)`` → normalised image coordinates ``(N,2)`` and depth ``(N,)``,
    through ``robot``'s camera mount and focal length.

    A point behind the camera gets depth ≤ 0; its coordinates are meaningless.
    """
    origin, rot = camera_pose(head_pitch, head_yaw, robot)
    local = np.einsum("nji,nj->ni", rot, np.atleast_2d(points) - origin)
    depth = local[:, 2]
    f = model.focal_px * robot.focal_scale
    with np.errstate(divide="ignore", invalid="ignore"):
        u = model.width / 2 + f * local[:, 0] / depth
        v = model.height / 2 + f * local[:, 1] / depth
    return np.stack([u / model.width, v / model.height], axis=1), depth


def pixel_to_plane(
    model: CameraModel,
    uv: np.ndarray,
    head_pitch: Angles,
    head_yaw: Angles,
    plane_z: float,
    robot: RobotModel = URDF_MODEL,
) -> tuple[np.ndarray, np.ndarray]:
    """Normalised image coordinates ``(N,2)`` → torso-frame points ``(N,3)`` on the plane z = plane_z,
    through ``robot``'s camera mount and focal length.

    Returns the points and a mask ``(N,)`` of rays that meet the plane in front of the camera.
    """
    uv = np.array(np.atleast_2d(uv), float)  # a new writable array: the compiled code takes one kind
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"pixels of shape {uv.shape}: expected (N, 2)")
    origin, rot = camera_pose(head_pitch, head_yaw, robot)
    if len(origin) not in (1, len(uv)):
        raise ValueError(f"{len(uv)} pixels for {len(origin)} head postures")
    points, valid = np.empty((len(uv), 3)), np.empty(len(uv), bool)
    size = (float(model.width), float(model.height))
    _meet_plane(origin, rot, uv, size, model.focal_px * robot.focal_scale, float(plane_z), points, valid)
    return points, valid


@njit(cache=True, nogil=True)
def _meet_plane(
    origin: np.ndarray,
    rot: np.ndarray,
    uv: np.ndarray,
    size: tuple[float, float],
    focal: float,
    plane_z: float,
    points: np.ndarray,
    valid: np.ndarray,
) -> None:
    """``pixel_to_plane``'s rays, compiled (a predict's one ray took a dozen numpy calls): writes the
    points ``(N,3)`` where the rays through ``uv`` ``(N,2)`` from the optical frames ``origin``
    ``(N,3)`` or ``(1,3)``, ``rot`` ``(N,3,3)`` or ``(1,3,3)``, meet z = ``plane_z``, and whether
    each meets it in front of the camera, ``valid`` ``(N,)`` (its point nan where not)."""
    width, height = size
    for row in range(len(uv)):
        pose = row if len(origin) > 1 else 0
        x, y = (uv[row, 0] * width - width / 2) / focal, (uv[row, 1] * height - height / 2) / focal
        ray = [rot[pose, k, 0] * x + rot[pose, k, 1] * y + rot[pose, k, 2] for k in range(3)]
        t = (plane_z - origin[pose, 2]) / ray[2] if ray[2] != 0.0 else math.nan
        valid[row] = math.isfinite(t) and t > 0.0
        for k in range(3):
            points[row, k] = origin[pose, k] + t * ray[k] if valid[row] else math.nan


def load_compiled() -> None:
    """Compile ``_meet_plane``, or load it from numba's cache on disk, before a server answers."""
    pixel_to_plane(CameraModel(), np.array([[0.5, 0.5]]), 0.3, 0.0, 0.0)
