"""The static 3D scene: Pepper from our URDF, the bench, the cube and the placement grid.

Scene names are path-style; the world frame is pybullet's (floor at z = 0, torso at 0.82 m).
"""

from __future__ import annotations

import numpy as np
import viser
import viser.transforms as vtf
from viser.extras import ViserUrdf

from server.robot import workbench as wb
from server.robot.camera import CameraModel, camera_pose
from server.robot.kinematics import TORSO_HEIGHT, URDF_PATH, chain_fk, load_chain

TORSO = np.array([0.0, 0.0, TORSO_HEIGHT])
BENCH_COLOUR = (176, 132, 92)
MARK_COLOUR = (220, 30, 30)


class MovedJointsUrdf(ViserUrdf):
    """viser's URDF display that resends only the frames of the joints that moved.

    ``ViserUrdf.update_cfg`` recomputes the whole kinematic tree and resends all 22 of Pepper's
    joint frames on every call (5.6 ms: a replay at 36 frames/s took a third of a core from the
    API beside it), where a replay moves one arm's five. A revolute joint's frame sits at its
    origin turned about its axis, so a moved one needs only its new rotation. A URDF with any other
    kind of moving joint (mimic, prismatic, planar, floating) takes viser's full update. Reads
    ViserUrdf's own fields, hence viser's upper bound in pyproject.toml.
    """

    _shown_cfg: np.ndarray | None = None  # the configuration the frames show; None: not yet shown
    _origins: dict[str, vtf.SO3] | None = None  # each joint's origin rotation; None: full updates only

    def update_cfg(self, configuration: np.ndarray) -> None:
        configuration = np.array(configuration, float)
        shown, self._shown_cfg = self._shown_cfg, configuration
        if shown is None or self._origins is None:
            super().update_cfg(configuration)
            joints = self._urdf.joint_map.values()
            if all(j.mimic is None and j.type in ("revolute", "continuous", "fixed") for j in joints):
                identity = np.eye(4)
                self._origins = {
                    j.name: vtf.SO3.from_matrix((identity if j.origin is None else j.origin)[:3, :3]) for j in joints
                }
            return
        names = self._urdf.actuated_joint_names
        angle = {name: now for name, before, now in zip(names, shown, configuration, strict=True) if before != now}
        for joint, frame in zip(self._joint_map_values, self._joint_frames, strict=True):
            if joint.name in angle:
                turn = vtf.SO3.exp(np.asarray(joint.axis, float) * angle[joint.name])
                frame.wxyz = (self._origins[joint.name] @ turn).wxyz


def add_robot(server: viser.ViserServer, name: str = "/robot") -> MovedJointsUrdf:
    server.scene.add_frame(name, position=TORSO, show_axes=False)
    return MovedJointsUrdf(server, URDF_PATH, root_node_name=name)


def arm_skeleton(arm: str, q: np.ndarray) -> np.ndarray:
    """World-frame points ``(4,3)`` shoulder → elbow → wrist → grasp point for joints ``(5,)``."""
    side = "L" if arm == "left" else "R"
    frames = [f"{side}Shoulder", f"{side}Elbow", f"{side.lower()}_wrist", f"{side.lower()}_gripper"]
    return np.stack([chain_fk(load_chain(f), q[None, : len(load_chain(f).revolute)])[0][0] for f in frames]) + TORSO


def draw_ghost_arm(server: viser.ViserServer, name: str, arm: str, q: np.ndarray, colour: tuple[int, int, int]) -> None:
    """A translucent stick figure of one arm: for start/end postures and the taught J_T."""
    points = arm_skeleton(arm, q)
    server.scene.add_line_segments(
        f"{name}/links", np.stack([points[:-1], points[1:]], axis=1), colour, thickness=0.012
    )
    for k, point in enumerate(points):
        server.scene.add_icosphere(f"{name}/joint{k}", radius=0.014, color=colour, position=point, opacity=0.5)


def add_workbench(server: viser.ViserServer, lighting: str = "full") -> None:
    """The bench, its placements, the floor and the lights (``plain``: no shadows, no environment map)."""
    top = TORSO[2] + wb.BENCH_TOP_Z
    size = np.array([wb.BENCH_X_RANGE[1] - wb.BENCH_X_RANGE[0], 2 * wb.BENCH_Y_RANGE[1], 0.03])
    centre = np.array([(wb.BENCH_X_RANGE[0] + wb.BENCH_X_RANGE[1]) / 2, 0.0, top - size[2] / 2])
    server.scene.add_box("/bench/top", BENCH_COLOUR, tuple(size), position=centre)
    markers = np.column_stack([wb.PLACEMENTS, np.full(len(wb.PLACEMENTS), top + 0.001)])
    server.scene.add_point_cloud("/bench/placements", markers, (40, 40, 40), point_size=0.008, point_shape="circle")
    server.scene.add_grid("/floor", width=4.0, height=4.0, cell_size=0.25)
    server.scene.add_light_hemisphere("/lights/sky", intensity=1.2)
    server.scene.add_light_directional("/lights/sun", intensity=1.5, position=(1.0, 1.0, 3.0))
    if lighting == "plain":
        server.scene.configure_default_lights(cast_shadow=False)
        server.scene.configure_environment_map(None)


def place_cube(server: viser.ViserServer, xy: np.ndarray) -> None:
    top = TORSO[2] + wb.BENCH_TOP_Z
    with server.atomic():
        server.scene.add_box(
            "/cube", (240, 240, 240), (wb.CUBE_SIZE,) * 3, position=(xy[0], xy[1], top + wb.CUBE_SIZE / 2)
        )
        server.scene.add_box(
            "/cube/mark", MARK_COLOUR, (wb.MARK_SIZE, wb.MARK_SIZE, 0.001), position=(0, 0, wb.CUBE_SIZE / 2 + 0.0005)
        )


def place_camera_frustum(server: viser.ViserServer, head_pitch: float, head_yaw: float, model: CameraModel) -> None:
    origin, rot = camera_pose(head_pitch, head_yaw)
    server.scene.add_camera_frustum(
        "/camera",
        fov=np.radians(model.vertical_fov_deg),
        aspect=model.width / model.height,
        scale=0.05,
        color=(30, 120, 220),
        wxyz=vtf.SO3.from_matrix(rot[0]).wxyz,
        position=origin[0] + TORSO,
    )


def set_initial_camera(server: viser.ViserServer) -> None:
    server.initial_camera.position = (0.95, 0.6, 1.25)  # close enough to see the hand and the mark
    server.initial_camera.look_at = (0.22, 0.0, 0.85)
