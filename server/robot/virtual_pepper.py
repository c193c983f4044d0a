"""A virtual Pepper that speaks NAOqi: the subset of ALMotion, ALMemory and ALVideoDevice that the
bridge uses, served over a real libqi session and backed by the pybullet scene and camera.

Signatures follow NAOqi 2.5's documentation: angles in radians, ``names`` a joint name, a chain
name ("LArm", "RArm", "Head", "Body") or a list of names; images in the ALImage container
``[width, height, layers, colorspace, seconds, microseconds, data, camera, left, top, right,
bottom angles]``. A compliant arm (stiffness 0) does not hold its posture: a scripted hand (the
synthetic demonstrator, ``VirtualPepperHand.guide``) moves it, as a teacher's hand would.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import qi

from server.robot import workbench as wb
from server.robot.camera import CameraModel
from server.robot.demonstrator import DEMO_RATE_HZ, kinesthetic_demo, solve_grasp_postures
from server.robot.kinematics import ARMS, arm_joint_names, head_limits, rest_posture
from server.robot.sim import Scene

CHAINS = {"LArm": arm_joint_names("left"), "RArm": arm_joint_names("right"), "Head": ["HeadYaw", "HeadPitch"]}
CHAINS["Body"] = CHAINS["Head"] + CHAINS["LArm"] + CHAINS["RArm"]
BOTTOM_CAMERA = 1  # NAOqi camera index of the mouth camera
RGB_COLORSPACE = 11  # kRGBColorSpace
QI_RESOLUTIONS = {1: (320, 240), 2: (640, 480)}  # kQVGA, kVGA
HEAD_SENSOR_KEY = "Device/SubDeviceList/{}/Position/Sensor/Value"
# ALImage: width, height, layers, colorspace, seconds, microseconds, data (raw buffer), camera id,
# left, top, right, bottom angles (rad).
AL_IMAGE = "(iiiiiiriffff)"


def expand(names) -> list[str]:
    """A NAOqi ``names`` argument → joint names."""
    if isinstance(names, str):
        names = [names]
    out: list[str] = []
    for name in names:
        if name in CHAINS:
            out += CHAINS[name]
        elif name in CHAINS["Body"]:
            out.append(name)
        else:
            raise RuntimeError(f"ALMotion: unknown joint or chain {name!r}")
    return out


class RobotState:
    """Joint angles and stiffnesses, shared by the services; the scene renders the camera."""

    def __init__(self, cube_placement: int = 20) -> None:
        self.lock = threading.RLock()
        self.angles = dict.fromkeys(CHAINS["Body"], 0.0)
        for arm in ARMS:
            self.angles.update(zip(arm_joint_names(arm), rest_posture(arm), strict=True))
        self.angles["HeadPitch"] = 0.2
        self.stiffness = dict.fromkeys(CHAINS["Body"], 1.0)
        self.scene = Scene()
        self.cube_xy = wb.PLACEMENTS[cube_placement].copy()
        self.scene.place_cube(self.cube_xy)
        self.moving = threading.Event()  # set while a commanded motion runs; cleared to stop it

    def get(self, names: list[str]) -> list[float]:
        with self.lock:
            return [float(self.angles[n]) for n in names]

    def set(self, names: list[str], values, *, guided: bool = False) -> None:
        """Commanded motion moves stiff joints only; the hand (``guided``) moves compliant ones."""
        with self.lock:
            for name, value in zip(names, values, strict=True):
                if guided == (self.stiffness[name] == 0.0):
                    self.angles[name] = float(value)


class ALMotion:
    def __init__(self, state: RobotState) -> None:
        self.state = state

    @qi.bind(qi.List(qi.Float), (qi.Dynamic, qi.Bool))
    def getAngles(self, names, useSensors):  # noqa: N802, N803 (NAOqi's names)
        return self.state.get(expand(names))

    @qi.bind(qi.List(qi.Float), (qi.Dynamic,))
    def getStiffnesses(self, names):  # noqa: N802
        with self.state.lock:
            return [self.state.stiffness[n] for n in expand(names)]

    @qi.bind(qi.Void, (qi.Dynamic, qi.Dynamic))
    def setStiffnesses(self, names, stiffnesses):  # noqa: N802
        joints = expand(names)
        values = stiffnesses if isinstance(stiffnesses, list) else [stiffnesses] * len(joints)
        with self.state.lock:
            for name, value in zip(joints, values, strict=True):
                self.state.stiffness[name] = float(min(1.0, max(0.0, value)))

    @qi.bind(qi.Void, (qi.Dynamic, qi.Dynamic, qi.Float))
    def setAngles(self, names, angles, fractionMaxSpeed):  # noqa: N802, N803
        joints = expand(names)
        values = angles if isinstance(angles, list) else [angles]
        self.state.set(joints, values)

    @qi.bind(qi.Void, (qi.Dynamic, qi.Dynamic, qi.Dynamic, qi.Bool))
    def angleInterpolation(self, names, angleLists, timeLists, isAbsolute):  # noqa: N802, N803
        """Blocking timed motion: ``angleLists[j][k]`` reached at ``timeLists[j][k]`` seconds."""
        joints = expand(names)
        angles = [a if isinstance(a, list) else [a] for a in angleLists]
        times = [t if isinstance(t, list) else [t] for t in timeLists]
        start_angles = self.state.get(joints)
        end = max(t[-1] for t in times)
        self.state.moving.set()
        began = time.monotonic()
        while self.state.moving.is_set():
            now = time.monotonic() - began
            values = []
            for j in range(len(joints)):
                knots_t = [0.0, *times[j]]
                knots_a = [start_angles[j], *(a if isAbsolute else start_angles[j] + a for a in angles[j])]
                values.append(float(np.interp(now, knots_t, knots_a)))
            self.state.set(joints, values)
            if now >= end:
                break
            time.sleep(0.01)
        self.state.moving.clear()

    @qi.bind(qi.Void, (qi.Dynamic,))
    def killTasksUsingResources(self, names):  # noqa: N802
        self.state.moving.clear()


class ALMemory:
    def __init__(self, state: RobotState) -> None:
        self.state = state

    @qi.bind(qi.Dynamic, (qi.String,))
    def getData(self, key):  # noqa: N802
        for joint in CHAINS["Head"]:
            if key == HEAD_SENSOR_KEY.format(joint):
                return self.state.get([joint])[0]
        raise RuntimeError(f"ALMemory: no data for key {key!r}")


class ALVideoDevice:
    def __init__(self, state: RobotState) -> None:
        self.state = state
        self.subscribers: dict[str, tuple[int, int]] = {}

    @qi.bind(qi.String, (qi.String, qi.Int32, qi.Int32, qi.Int32, qi.Int32))
    def subscribeCamera(self, name, cameraIndex, resolution, colorSpace, fps):  # noqa: N802, N803
        if cameraIndex != BOTTOM_CAMERA or resolution not in QI_RESOLUTIONS or colorSpace != RGB_COLORSPACE:
            raise RuntimeError("ALVideoDevice: this robot serves the bottom camera, kQVGA/kVGA, kRGBColorSpace")
        handle = f"{name}_{len(self.subscribers)}"
        self.subscribers[handle] = QI_RESOLUTIONS[resolution]
        return handle

    @qi.bind(AL_IMAGE, (qi.String,))
    def getImageRemote(self, handle):  # noqa: N802
        if handle not in self.subscribers:
            raise RuntimeError(f"ALVideoDevice: unknown subscriber {handle!r}")
        width, height = self.subscribers[handle]
        model = CameraModel(width, height)
        pitch, yaw = self.state.get(["HeadPitch", "HeadYaw"])
        with self.state.lock:
            image = self.state.scene.render_camera(pitch, yaw, model)
        now = time.time()
        half_h = float(np.radians(model.horizontal_fov_deg) / 2)
        half_v = float(np.radians(model.vertical_fov_deg) / 2)
        return [
            width,
            height,
            3,
            RGB_COLORSPACE,
            int(now),
            int((now % 1) * 1e6),
            image.tobytes(),
            BOTTOM_CAMERA,
            -half_h,
            -half_v,
            half_h,
            half_v,
        ]

    @qi.bind(qi.Void, (qi.String,))
    def unsubscribe(self, handle):
        self.subscribers.pop(handle, None)


class VirtualPepperHand:
    """The teacher's hand: guides a compliant arm through a synthetic demonstration.

    The demonstrations are planned when the robot starts, so that guiding costs the robot's process
    no computing while a recording samples it (a busy process answers getAngles late).
    """

    def __init__(self, state: RobotState) -> None:
        self.state = state
        rng = np.random.default_rng(0)
        self.paths = {
            arm: {
                p: kinesthetic_demo(rng, arm, rest_posture(arm), q)
                for p, q in solve_grasp_postures(arm, _side(arm)).items()
            }
            for arm in ARMS
        }

    @qi.bind(qi.Void, (qi.Int32,))
    def placeCube(self, placement):  # noqa: N802
        """Put the cube on one of the bench's placements."""
        with self.state.lock:
            self.state.cube_xy = wb.PLACEMENTS[placement].copy()
            self.state.scene.place_cube(self.state.cube_xy)

    @qi.bind(qi.Float, (qi.String, qi.Int32))
    def guide(self, arm, placement):
        """Move the (compliant) ``arm`` to its grasp of ``placement`` in real time; returns seconds."""
        if placement not in self.paths[arm]:
            raise RuntimeError(f"the {arm} arm does not grasp placement {placement}")
        names = arm_joint_names(arm)
        self.placeCube(placement)
        planned = self.paths[arm][placement]
        # The hand takes the arm where it is and joins the planned motion within 0.4 s.
        join = np.linspace(np.array(self.state.get(names)), planned[0], int(0.4 * DEMO_RATE_HZ))
        path = np.concatenate([join, planned])
        began = time.monotonic()
        for k, sample in enumerate(path):
            self.state.set(names, sample, guided=True)
            time.sleep(max(0.0, began + (k + 1) / DEMO_RATE_HZ - time.monotonic()))
        return float(len(path) / DEMO_RATE_HZ)

    @qi.bind(qi.Void, (qi.Float, qi.Float))
    def turnHead(self, pitch, yaw):  # noqa: N802
        lower, upper = head_limits()
        self.state.set(
            ["HeadPitch", "HeadYaw"],
            [float(np.clip(pitch, lower[0], upper[0])), float(np.clip(yaw, lower[1], upper[1]))],
        )


def guide_when_compliant(state: RobotState, hand: VirtualPepperHand, stop: threading.Event) -> None:
    """Stand in for the teacher: whenever an arm goes compliant, guide it to the next placement."""
    turn = dict.fromkeys(ARMS, 0)
    while not stop.is_set():
        for arm in ARMS:
            chain = "LArm" if arm == "left" else "RArm"
            with state.lock:
                compliant = all(state.stiffness[n] == 0.0 for n in CHAINS[chain])
            if compliant:
                time.sleep(1.0)  # the teacher takes hold of the arm
                placements = _side(arm)
                hand.guide(arm, placements[turn[arm] % len(placements)])
                turn[arm] += 1
                # The teacher lets go only when the arm is made stiff again.
                while not stop.is_set() and all(state.stiffness[n] == 0.0 for n in CHAINS[chain]):
                    time.sleep(0.1)
        time.sleep(0.1)


def _side(arm: str) -> list[int]:
    return [p for p in range(len(wb.PLACEMENTS)) if wb.arm_for_side(wb.PLACEMENTS[p][1]) == arm]


def serve(url: str = "tcp://127.0.0.1:9559") -> tuple[qi.Session, RobotState, VirtualPepperHand]:
    """Start the services on ``url``; returns the session (close it to stop), the state and the hand."""
    state = RobotState()
    hand = VirtualPepperHand(state)
    session = qi.Session()
    session.listenStandalone(url)
    for name, service in (
        ("ALMotion", ALMotion(state)),
        ("ALMemory", ALMemory(state)),
        ("ALVideoDevice", ALVideoDevice(state)),
        ("VirtualPepperHand", hand),
    ):
        session.registerService(name, service)
    return session, state, hand
