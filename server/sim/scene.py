"""The pybullet scene: Pepper, the bench and the cube; mouth-camera rendering; arm execution.

The scene runs in DIRECT mode (no window) with the TinyRenderer, so images are deterministic.
Its public API takes torso-frame positions like the rest of ``server.robot``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
import pybullet as pb

from server.robot import workbench as wb
from server.robot.camera import CameraModel, camera_pose
from server.robot.kinematics import ARMS, TORSO_HEIGHT, Arm, arm_fk, arm_joint_names, rest_posture, robot_urdf
from server.robot.robot_model import URDF_MODEL, RobotModel

SIM_RATE_HZ = 240
ARM_LINK_SUFFIXES = ("Bicep", "Elbow", "ForeArm", "_wrist")
# Where the cube goes when it should not be in view ("no cube" images).
AWAY = (5.0, 5.0)
_TORSO_OFFSET = np.array([0.0, 0.0, TORSO_HEIGHT])


@dataclass
class ExecutionResult:
    final_q: np.ndarray  # (5,) joint angles reached
    grasp_point: np.ndarray  # (3,) torso frame
    distance_to_target: float  # metres from the grasp point to the mark's centre
    contacts: list[str] = field(default_factory=list)  # "LForeArm-bench", "LForeArm-torso", …

    @property
    def hit_bench(self) -> bool:
        return any(c.endswith("-bench") for c in self.contacts)


class Scene:
    """One pybullet physics client holding the robot, the bench and the cube.

    ``robot`` is the simulated robot's truth: its links and camera as built, and its encoders'
    offsets, applied where joint angles cross the scene's interface (``set_joints`` takes and
    ``execute`` returns angles as the encoders report them, as a real robot's API would).
    """

    def __init__(self, robot: RobotModel = URDF_MODEL) -> None:
        self.truth = robot
        self._encoder_offsets = {
            name: offset
            for arm in ARMS
            for name, offset in zip(arm_joint_names(arm), robot.joint_offsets(arm), strict=True)
        }
        self.client = pb.connect(pb.DIRECT)
        self._pb = {"physicsClientId": self.client}
        pb.setGravity(0, 0, -9.81, **self._pb)
        pb.setTimeStep(1.0 / SIM_RATE_HZ, **self._pb)
        flags = pb.URDF_USE_INERTIA_FROM_FILE | pb.URDF_USE_SELF_COLLISION | pb.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT
        urdf = str(robot_urdf(robot))
        self.robot = pb.loadURDF(urdf, _TORSO_OFFSET.tolist(), useFixedBase=True, flags=flags, **self._pb)
        self.joint_index: dict[str, int] = {}
        self.link_name: dict[int, str] = {-1: "torso"}
        for i in range(pb.getNumJoints(self.robot, **self._pb)):
            info = pb.getJointInfo(self.robot, i, **self._pb)
            self.joint_index[info[1].decode()] = i
            self.link_name[i] = info[12].decode()
        self.bench = self._make_bench()
        self.cube = self._make_cube()
        self.cube_xy = np.array(AWAY)
        self.rest_arms()
        for i in self.link_name:
            # The hand closes around the cube: we judge a grasp by distance, not by contact forces.
            pb.setCollisionFilterPair(self.robot, self.cube, i, -1, 0, **self._pb)

    def close(self) -> None:
        if pb.isConnected(self.client):
            pb.disconnect(self.client)

    def __enter__(self) -> Scene:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _make_bench(self) -> int:
        (x0, x1), (y0, y1) = wb.BENCH_X_RANGE, wb.BENCH_Y_RANGE
        half = [(x1 - x0) / 2, (y1 - y0) / 2, wb.BENCH_THICKNESS / 2]
        centre = [(x0 + x1) / 2, (y0 + y1) / 2, wb.BENCH_HEIGHT - wb.BENCH_THICKNESS / 2]
        top_col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, **self._pb)
        top_vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=[0.06, 0.06, 0.07, 1], **self._pb)
        leg_half = [0.02, 0.02, (wb.BENCH_HEIGHT - wb.BENCH_THICKNESS) / 2]
        leg_vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=leg_half, rgbaColor=[0.1, 0.1, 0.1, 1], **self._pb)
        # Four legs, set back from the front edge so that Pepper's base fits under the bench.
        leg_z = leg_half[2] - centre[2]
        legs = [
            [lx - centre[0], ly - centre[1], leg_z] for lx in (x0 + 0.2, x1 - 0.03) for ly in (y0 + 0.03, y1 - 0.03)
        ]
        n = len(legs)
        return pb.createMultiBody(
            baseMass=0,
            baseCollisionShapeIndex=top_col,
            baseVisualShapeIndex=top_vis,
            basePosition=centre,
            linkMasses=[0] * n,
            linkCollisionShapeIndices=[-1] * n,
            linkVisualShapeIndices=[leg_vis] * n,
            linkPositions=legs,
            linkOrientations=[[0, 0, 0, 1]] * n,
            linkInertialFramePositions=[[0, 0, 0]] * n,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
            linkParentIndices=[0] * n,
            linkJointTypes=[pb.JOINT_FIXED] * n,
            linkJointAxis=[[0, 0, 1]] * n,
            **self._pb,
        )

    def _make_cube(self) -> int:
        half = wb.CUBE_SIZE / 2
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=[half] * 3, **self._pb)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=[half] * 3, rgbaColor=[0.85, 0.78, 0.62, 1], **self._pb)
        mark_half = [wb.MARK_SIZE / 2, wb.MARK_SIZE / 2, 0.0001]
        mark = pb.createVisualShape(pb.GEOM_BOX, halfExtents=mark_half, rgbaColor=[0.9, 0.05, 0.05, 1], **self._pb)
        return pb.createMultiBody(
            baseMass=0,
            baseCollisionShapeIndex=col,
            baseVisualShapeIndex=vis,
            basePosition=[AWAY[0], AWAY[1], 0],
            linkMasses=[0],
            linkCollisionShapeIndices=[-1],
            linkVisualShapeIndices=[mark],
            linkPositions=[[0, 0, half + mark_half[2]]],
            linkOrientations=[[0, 0, 0, 1]],
            linkInertialFramePositions=[[0, 0, 0]],
            linkInertialFrameOrientations=[[0, 0, 0, 1]],
            linkParentIndices=[0],
            linkJointTypes=[pb.JOINT_FIXED],
            linkJointAxis=[[0, 0, 1]],
            **self._pb,
        )

    def place_cube(self, xy: np.ndarray | tuple[float, float]) -> None:
        """Put the cube on the bench at torso-frame ``xy`` ``(2,)``; AWAY removes it from view."""
        xy = np.asarray(xy, float)
        z = TORSO_HEIGHT + wb.BENCH_TOP_Z + wb.CUBE_SIZE / 2
        pb.resetBasePositionAndOrientation(self.cube, [xy[0], xy[1], z], [0, 0, 0, 1], **self._pb)
        self.cube_xy = xy

    def remove_cube(self) -> None:
        """Out of the camera's sight (far off the bench)."""
        self.place_cube(AWAY)

    def place_cube_at(self, placement: int) -> None:
        """Put the cube on one of the 24 marked placements (index into ``workbench.PLACEMENTS``)."""
        self.place_cube(wb.PLACEMENTS[placement])

    def set_joints(self, names: list[str], values: npt.ArrayLike) -> None:
        """Joints to the angles their encoders would report as ``values``."""
        for name, value in zip(names, np.asarray(values, float), strict=True):
            true_angle = float(value) + self._encoder_offsets.get(name, 0.0)
            pb.resetJointState(self.robot, self.joint_index[name], true_angle, **self._pb)

    def _read_arm(self, arm: Arm) -> np.ndarray:
        """``(5,)`` the arm's angles as its encoders report them."""
        names = arm_joint_names(arm)
        true = np.array([pb.getJointState(self.robot, self.joint_index[n], **self._pb)[0] for n in names])
        return true - self.truth.joint_offsets(arm)

    def set_arm(self, arm: Arm, q: np.ndarray) -> None:
        self.set_joints(arm_joint_names(arm), q)

    def rest_arms(self) -> None:
        """Both arms to the rest posture, out of the mouth camera's view."""
        for arm in ARMS:
            self.set_arm(arm, rest_posture(arm))

    def render_camera(self, head_pitch: float, head_yaw: float, model: CameraModel | None = None) -> np.ndarray:
        """The mouth camera's RGB image ``(H,W,3)`` uint8 at the given head angles, through the
        truth's camera mount and focal length (``model`` is the camera's nominal spec)."""
        model = model or CameraModel()
        self.set_joints(["HeadPitch", "HeadYaw"], [head_pitch, head_yaw])
        origin, rot = camera_pose(head_pitch, head_yaw, self.truth)
        world_from_gl = np.eye(4)
        # OpenGL's camera looks down -z with y up; our optical frame looks down +z with y down.
        world_from_gl[:3, :3] = rot[0] @ np.diag([1.0, -1.0, -1.0])
        world_from_gl[:3, 3] = origin[0] + _TORSO_OFFSET
        view = np.linalg.inv(world_from_gl)
        fov_deg = float(np.degrees(2 * np.arctan((model.height / 2) / (model.focal_px * self.truth.focal_scale))))
        projection = list(pb.computeProjectionMatrixFOV(fov_deg, model.width / model.height, 0.01, 5.0, **self._pb))
        # TinyRenderer samples pixel i at coordinate i, not at its centre i + 0.5: shift the image
        # half a pixel right and down so that renders follow the camera model's convention.
        projection[8] += 1.0 / model.width
        projection[9] += 1.0 / model.height
        _, _, rgba, _, _ = pb.getCameraImage(
            model.width,
            model.height,
            viewMatrix=view.T.flatten().tolist(),
            projectionMatrix=projection,
            renderer=pb.ER_TINY_RENDERER,
            shadow=0,
            lightDirection=[0.3, 0.2, 1.0],
            flags=pb.ER_NO_SEGMENTATION_MASK,
            **self._pb,
        )
        return np.asarray(rgba, np.uint8).reshape(model.height, model.width, 4)[:, :, :3].copy()

    def execute(self, arm: Arm, trajectory: np.ndarray, rate_hz: float, settle_s: float = 0.5) -> ExecutionResult:
        """Run ``trajectory`` ``(T,5)`` on ``arm`` with position control, one target per sample.

        The arm starts at the first sample; each later sample is the motors' target for
        1/rate_hz seconds; the last one is held for ``settle_s``. Contacts of the arm's links with
        the bench, the body or the other arm are collected along the way.
        """
        trajectory = np.asarray(trajectory, float)
        indices = [self.joint_index[n] for n in arm_joint_names(arm)]
        offsets = self.truth.joint_offsets(arm)
        self.set_arm(arm, trajectory[0])
        steps_per_sample = max(1, round(SIM_RATE_HZ / rate_hz))
        targets = list(trajectory[1:]) + [trajectory[-1]] * max(1, round(settle_s * SIM_RATE_HZ / steps_per_sample))
        contacts: set[str] = set()
        for target in targets:
            pb.setJointMotorControlArray(
                self.robot,
                indices,
                pb.POSITION_CONTROL,
                targetPositions=(target + offsets).tolist(),
                forces=[40.0] * 5,
                positionGains=[0.3] * 5,
                **self._pb,
            )
            for _ in range(steps_per_sample):
                pb.stepSimulation(**self._pb)
            contacts |= self._arm_contacts(arm)
        final_q = self._read_arm(arm)
        grasp_point = arm_fk(arm, final_q[None], self.truth)[0][0]
        distance = float(np.linalg.norm(grasp_point - wb.mark_centre(self.cube_xy)))
        return ExecutionResult(final_q, grasp_point, distance, sorted(contacts))

    def bench_clearance(self, arm: Arm, path: np.ndarray, reach: float = 0.05) -> float:
        """The smallest distance (m) between any of the arm's links and the bench along ``path``
        ``(T,5)``, posed kinematically sample by sample; ``reach`` when nothing comes nearer."""
        links = self._arm_links(arm)
        before = self._read_arm(arm)
        nearest = reach
        for q in np.atleast_2d(path):
            self.set_arm(arm, q)
            for link in links:
                points = pb.getClosestPoints(self.robot, self.bench, reach, linkIndexA=link, **self._pb)
                if points:
                    nearest = min(nearest, min(p[8] for p in points))
        self.set_arm(arm, before)  # leave the scene as it was (the camera may be looking past the arm)
        return float(nearest)

    def _arm_links(self, arm: Arm) -> set[int]:
        prefix = "L" if arm == "left" else "R"
        return {
            i
            for i, name in self.link_name.items()
            if (name.startswith(prefix) or name.startswith(prefix.lower() + "_")) and name.endswith(ARM_LINK_SUFFIXES)
        }

    def _arm_contacts(self, arm: Arm) -> set[str]:
        prefix = "L" if arm == "left" else "R"
        own = {
            i for i, name in self.link_name.items() if name.startswith(prefix) or name.startswith(prefix.lower() + "_")
        }
        arm_links = {i for i in own if self.link_name[i].endswith(ARM_LINK_SUFFIXES)}
        found = set()
        # pybullet keeps manifold points up to a few mm apart; only touching or penetrating counts.
        for point in pb.getContactPoints(self.robot, self.bench, **self._pb):
            if point[3] in arm_links and point[8] <= 0.0:
                found.add(f"{self.link_name[point[3]]}-bench")
        for point in pb.getContactPoints(self.robot, self.robot, **self._pb):
            if point[8] > 0.0:
                continue
            a, b = point[3], point[4]
            for mine, other in ((a, b), (b, a)):
                if mine in arm_links and other not in own:
                    found.add(f"{self.link_name[mine]}-{self.link_name[other]}")
        return found


class SceneHolder:
    """One pybullet scene per app; pybullet clients are not thread-safe, so callers take turns."""

    def __init__(self, robot: RobotModel = URDF_MODEL) -> None:
        self.scene = Scene(robot)
        self.lock = threading.Lock()
