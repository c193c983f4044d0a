"""A virtual Pepper that behaves as NAOqi 2.5 documents it, served over a real libqi session and
backed by the pybullet scene and camera: ALMotion, ALRobotPosture, ALMemory and ALVideoDevice, with
ALSystem, ALBattery and ALAutonomousLife for what a connecting client asks first.

What NAOqi does and this does too: ``names`` is a joint, a chain ("Head", "LArm", "RArm", "Leg",
"Body") or a list of both; a chain's arm includes its hand (LArm: 6 joints, Body: Pepper's 17);
commanded angles are clamped to the joint's limits; a joint moves no faster than its maximum
velocity (``setAngles`` at a fraction of it, ``angleInterpolation`` saturated at it, so a too-short
time makes the motion late, never faster); a joint with stiffness 0 does not follow commands (a hand
moves it); motions are tasks with ids that ``getTaskList`` lists and ``killTask`` /
``killTasksUsingResources`` / ``killAll`` stop; a new motion on a joint ends the one it replaces.
ALMemory holds ``Device/SubDeviceList/<Joint>/Position/{Sensor,Actuator}/Value`` for every joint and
``…/Stiffness/Actuator/Value``; events (the hands' back touch sensors ``HandLeftBackTouched`` /
``HandRightBackTouched``: 1.0 on touch, 0.0 on release) reach ``subscriber(name).signal``.
Images come in the ALImage container ``[width, height, layers, colorspace, seconds, microseconds,
data, camera, left, top, right, bottom angles]``.

The scripted teacher's hand (``VirtualPepperHand``) guides a compliant arm through a synthetic
demonstration and can touch a hand's back, as a person would.
"""

from __future__ import annotations

import itertools
import threading
import time
from dataclasses import dataclass, field

import numpy as np
import qi

from server.robot import workbench as wb
from server.robot.camera import CameraModel
from server.robot.kinematics import ARMS, arm_chain, arm_fk, arm_joint_names, head_chain, rest_posture
from server.robot.naoqi import RobotLogin, parse_endpoint
from server.sim.demonstrator import DEMO_RATE_HZ, kinesthetic_demo, solve_grasp_postures
from server.sim.execution import ExecutionErrors
from server.sim.naoqi_login import LoginFront
from server.sim.scene import Scene

BODY = [
    "HeadYaw",
    "HeadPitch",
    *arm_joint_names("left"),
    "LHand",
    "HipRoll",
    "HipPitch",
    "KneePitch",
    *arm_joint_names("right"),
    "RHand",
]
CHAINS = {"Head": BODY[0:2], "LArm": BODY[2:8], "Leg": BODY[8:11], "RArm": BODY[11:17], "Body": BODY}
ARM_CHAIN = {"left": "LArm", "right": "RArm"}
ARM_JOINTS = set(CHAINS["LArm"]) | set(CHAINS["RArm"])
# Pepper's joints the URDF keeps fixed or leaves out: (lower, upper, max velocity) from NAOqi's joint
# pages. The hand's angle is its opening fraction.
UNMODELLED_LIMITS = {
    "LHand": (0.02, 0.98, 12.56),
    "RHand": (0.02, 0.98, 12.56),
    "HipRoll": (-0.514872, 0.514872, 2.27032),
    "HipPitch": (-1.03847, 1.03847, 2.93276),
    "KneePitch": (-0.514872, 0.514872, 2.93276),
}
MAX_TORQUE = {  # N·m, the fourth value of getLimits
    "HeadYaw": 5.428,
    "HeadPitch": 2.666,
    "ShoulderPitch": 5.428,
    "ShoulderRoll": 2.666,
    "ElbowYaw": 5.428,
    "ElbowRoll": 2.666,
    "WristYaw": 0.2014,
    "Hand": 0.144,
    "HipRoll": 10.1884,
    "HipPitch": 19.787,
    "KneePitch": 27.702,
}
COMPLIANCE_FLOOR = 0.6  # a refusing robot's arms: stiff enough to hold themselves up
TICK_S = 0.01  # the motion controller's period (NAOqi's DCM runs at 100 Hz as well)
POSTURES = {  # Pepper's predefined postures; "Stand" is StandInit's other name
    "StandInit": {
        "HeadYaw": 0.0,
        "HeadPitch": -0.21,
        **dict(zip(arm_joint_names("left"), rest_posture("left").tolist(), strict=True)),
        **dict(zip(arm_joint_names("right"), rest_posture("right").tolist(), strict=True)),
        "LHand": 0.6,
        "RHand": 0.6,
        "HipRoll": 0.0,
        "HipPitch": -0.03,
        "KneePitch": 0.0,
    },
    "StandZero": {**dict.fromkeys(BODY, 0.0), "LHand": 0.6, "RHand": 0.6},
}
POSTURES["Stand"] = POSTURES["StandInit"]
POSTURES["Crouch"] = {**POSTURES["StandInit"], "HeadPitch": 0.637045, "HipPitch": -1.03847, "KneePitch": 0.514872}
BOTTOM_CAMERA = 1  # NAOqi camera index of the mouth camera
RGB_COLORSPACE = 11  # kRGBColorSpace
QI_RESOLUTIONS = {1: (320, 240), 2: (640, 480)}  # kQVGA, kVGA
SENSOR_KEY = "Device/SubDeviceList/{}/Position/Sensor/Value"
ACTUATOR_KEY = "Device/SubDeviceList/{}/Position/Actuator/Value"
STIFFNESS_KEY = "Device/SubDeviceList/{}/Stiffness/Actuator/Value"
BODY_TYPE_KEY = "RobotConfig/Body/Type"
TEMPERATURE_KEY = "Device/SubDeviceList/{}/Temperature/Sensor/Value"  # °C
VELOCITY_CLIPPED_EVENT = "ALMotion/Safety/ChainVelocityClipped"
RESTING_TEMPERATURE_C = 34.0  # a motor idle in a room
NAOQI_VERSION = "2.5.10.7"  # the last NAOqi 2.5 release Pepper shipped with
NAOQI_29_VERSION = "2.9.5.172"  # an Android Pepper's NAOqi, played on tcps:// with a login
TOUCH_EVENTS = {"left": "HandLeftBackTouched", "right": "HandRightBackTouched"}
# ALImage: width, height, layers, colorspace, seconds, microseconds, data (raw buffer), camera id,
# left, top, right, bottom angles (rad).
AL_IMAGE = "(iiiiiiriffff)"


def joint_limits() -> dict[str, tuple[float, float, float, float]]:
    """Joint → (lower, upper, max velocity, max torque), as ALMotion.getLimits gives them."""
    limits = {}
    for chain in (arm_chain("left"), arm_chain("right"), head_chain()):
        for joint in chain.revolute:
            limits[joint.name] = (joint.lower, joint.upper, joint.velocity)
    limits.update(UNMODELLED_LIMITS)
    return {name: (*limits[name], MAX_TORQUE[name.removeprefix("L").removeprefix("R")]) for name in BODY}


LIMITS = joint_limits()


def expand(names) -> list[str]:
    """A NAOqi ``names`` argument (joint, chain or a list of them) → joint names."""
    if isinstance(names, str):
        names = [names]
    if not isinstance(names, list) or not names:
        raise RuntimeError(f"ALMotion: names must be a joint, a chain or a list of them, got {names!r}")
    out: list[str] = []
    for name in names:
        if name in CHAINS:
            out += CHAINS[name]
        elif name in LIMITS:
            out.append(name)
        else:
            raise RuntimeError(f"ALMotion: {name!r} is not a joint or chain of Pepper (known: {', '.join(CHAINS)})")
    return out


def per_joint(values, joints: list[str], what: str) -> list[float]:
    """A scalar or a list of ``len(joints)`` numbers → one float per joint."""
    if isinstance(values, int | float):
        values = [values] * len(joints)
    if not isinstance(values, list) or len(values) != len(joints):
        raise RuntimeError(f"ALMotion: {what} needs one value per joint ({len(joints)}), got {values!r}")
    return [float(v) for v in values]


def clamp(name: str, angle: float) -> float:
    lower, upper = LIMITS[name][:2]
    return min(upper, max(lower, float(angle)))


@dataclass
class Task:
    """A running motion: what it is, the joints it holds, and how to stop it. A killed task stops
    where its joints are; one replaced by a newer motion leaves them to that motion."""

    name: str
    joints: set[str]
    killed: threading.Event = field(default_factory=threading.Event)
    done: threading.Event = field(default_factory=threading.Event)


class RobotState:
    """Joint angles, commands and stiffnesses; a 100 Hz controller moves stiff joints toward their
    commands no faster than allowed. The scene renders the camera."""

    def __init__(
        self, cube_placement: int = 20, refuse_compliance: bool = False, execution: ExecutionErrors | None = None
    ) -> None:
        self.lock = threading.RLock()
        self.execution = execution  # how its stiff arms miss their commands (sag, backlash, reflexes)
        # As a NAOqi 2.9 robot whose safety reflexes stay on: its arms never go below this stiffness.
        self.arm_stiffness_floor = COMPLIANCE_FLOOR if refuse_compliance else 0.0
        self.angles = dict(POSTURES["StandInit"])
        self.angles["HeadPitch"] = 0.2
        self.commands = dict(self.angles)
        self.targets = dict(self.angles)  # where each joint comes to rest for its command (execution errors)
        self.direction = dict.fromkeys(BODY, 0.0)  # the sign of each joint's last commanded motion
        self.speeds = {name: LIMITS[name][2] for name in BODY}  # rad/s toward the command
        self.started = dict.fromkeys(BODY, 0.0)  # when a joint at rest was last set moving
        self.stiffness = dict.fromkeys(BODY, 1.0)
        self.temperatures = dict.fromkeys(BODY, RESTING_TEMPERATURE_C)  # °C, set by the hand's setTemperature
        # NAOqi's reflexes, all on as a robot boots: external collision protection per arm, smart
        # stiffness, the fall manager
        self.collision_protection = {"LArm": True, "RArm": True}
        self.smart_stiffness = True
        self.fall_manager = True
        self.held: set[str] = set()  # joints a hand holds still: the controller cannot move them
        self.tasks: dict[int, Task] = {}
        self.ids = itertools.count(1)
        self.listeners: dict[str, list[qi.Signal]] = {}
        self.memory: dict[str, object] = {}
        self.scene = Scene()
        self.cube_xy = wb.PLACEMENTS[cube_placement].copy()
        self.scene.place_cube(self.cube_xy)
        self._retarget(list(ARM_JOINTS))
        self.stop = threading.Event()
        threading.Thread(target=self._control, daemon=True).start()

    def get(self, names: list[str], sensors: bool = True) -> list[float]:
        with self.lock:
            source = self.angles if sensors else self.commands
            return [float(source[n]) for n in names]

    def command(self, names: list[str], angles: list[float], speeds: list[float]) -> None:
        """Stiff joints head for ``angles`` (clamped) at ``speeds`` (capped at their maximum)."""
        now = time.monotonic()
        with self.lock:
            for name, angle, speed in zip(names, angles, speeds, strict=True):
                if self.angles[name] == self.targets[name]:
                    self.started[name] = now  # a joint at rest moves from now, not from the last tick
                new = clamp(name, angle)
                if new != self.commands[name]:
                    self.direction[name] = float(np.sign(new - self.commands[name]))
                self.commands[name] = new
                self.speeds[name] = min(max(speed, 0.0), self.top_speed(name))
            self._retarget(names)

    def top_speed(self, name: str) -> float:
        """The fastest a joint moves (rad/s): its limit, or its reflex limit with execution errors."""
        if self.execution is not None and name in ARM_JOINTS:
            return LIMITS[name][2] * self.execution.reflex_speed
        return LIMITS[name][2]

    def _retarget(self, names: list[str]) -> None:
        """Where the joints of the arms among ``names`` come to rest for their commands: the
        command itself, or (with execution errors, stiff) short of it by sag and backlash."""
        for name in names:
            self.targets[name] = self.commands[name]
        for arm in ARMS:
            joints = arm_joint_names(arm)
            if self.execution is None or not set(joints) & set(names):
                continue
            stiffness = min(self.stiffness[j] for j in joints)
            command = np.array([self.commands[j] for j in joints])
            direction = np.array([self.direction[j] for j in joints])
            settled = self.execution.settled(arm, command, direction, stiffness)
            for joint, value in zip(joints, settled, strict=True):
                self.targets[joint] = clamp(joint, float(value))

    def guide(self, names: list[str], values) -> None:
        """The teacher's hand moves compliant joints (stiff ones resist it)."""
        with self.lock:
            for name, value in zip(names, values, strict=True):
                if self.stiffness[name] == 0.0:
                    self.angles[name] = self.commands[name] = self.targets[name] = clamp(name, value)

    def set_stiffness(self, names: list[str], values: list[float]) -> None:
        with self.lock:
            for name, value in zip(names, values, strict=True):
                if self.stiffness[name] == 0.0 and value > 0.0:
                    self.commands[name] = self.angles[name]  # a joint stiffened holds where it is
                floor = self.arm_stiffness_floor if name in ARM_JOINTS else 0.0
                self.stiffness[name] = min(1.0, max(floor, float(value)))
            self._retarget(names)

    def start_task(self, name: str, joints: list[str]) -> tuple[int, Task]:
        """Register a motion; the tasks it takes joints from end."""
        task = Task(name, set(joints))
        with self.lock:
            for other in self.tasks.values():
                if other.joints & task.joints:
                    other.killed.set()
            motion_id = next(self.ids)
            self.tasks[motion_id] = task
        return motion_id, task

    def end_task(self, motion_id: int) -> None:
        with self.lock:
            task = self.tasks.pop(motion_id, None)
        if task is not None:
            task.done.set()

    def hold(self, joints: set[str]) -> None:
        """Stop where they are (a killed motion)."""
        with self.lock:
            for name in joints:
                self.commands[name] = self.targets[name] = self.angles[name]

    def arrived(self, joints: list[str]) -> bool:
        with self.lock:
            return all(self.stiffness[n] == 0.0 or abs(self.angles[n] - self.targets[n]) < 1e-6 for n in joints)

    def raise_event(self, key: str, value) -> None:
        self.memory[key] = value
        for signal in self.listeners.get(key, []):
            signal(value)

    def _control(self) -> None:
        last = time.monotonic()
        while not self.stop.is_set():
            time.sleep(TICK_S)
            with self.lock:
                now = time.monotonic()
                for name in BODY:
                    if self.stiffness[name] == 0.0 or name in self.held:
                        continue
                    gap = self.targets[name] - self.angles[name]
                    # Never faster than allowed: a joint covers at most speed × the time it has moved.
                    step = self.speeds[name] * (now - max(last, self.started[name]))
                    self.angles[name] = (
                        self.targets[name] if abs(gap) <= step else self.angles[name] + step * np.sign(gap)
                    )
                last = now


# libqi runs one call at a time per object unless told otherwise; NAOqi's modules take calls
# concurrently (a kill must reach a running interpolation). The state has its own lock.
@qi.multiThreaded()
class ALMotion:
    def __init__(self, state: RobotState) -> None:
        self.state = state

    # --- joints --------------------------------------------------------------------------------

    @qi.bind(qi.List(qi.String), (qi.String,))
    def getBodyNames(self, name):  # noqa: N802 (NAOqi's names)
        return expand(name)

    @qi.bind(qi.List(qi.Float), (qi.Dynamic, qi.Bool))
    def getAngles(self, names, useSensors):  # noqa: N802, N803
        """Sensed angles, or (``useSensors`` false) the commanded ones."""
        return self.state.get(expand(names), bool(useSensors))

    @qi.bind(qi.List(qi.List(qi.Float)), (qi.Dynamic,))
    def getLimits(self, name):  # noqa: N802
        """[[min angle, max angle, max velocity, max torque]] per joint."""
        return [list(LIMITS[joint]) for joint in expand(name)]

    @qi.bind(qi.Void, (qi.Dynamic, qi.Dynamic, qi.Float))
    def setAngles(self, names, angles, fractionMaxSpeed):  # noqa: N802, N803
        """Non-blocking: head for ``angles`` at ``fractionMaxSpeed`` (0..1) of each joint's maximum."""
        joints = expand(names)
        targets = per_joint(angles, joints, "angles")
        fraction = min(1.0, max(0.0, float(fractionMaxSpeed)))
        self._move(joints, targets, fraction)

    @qi.bind(qi.Void, (qi.Dynamic, qi.Dynamic, qi.Float))
    def changeAngles(self, names, changes, fractionMaxSpeed):  # noqa: N802, N803
        """Non-blocking, relative to the current command."""
        joints = expand(names)
        deltas = per_joint(changes, joints, "changes")
        current = self.state.get(joints, sensors=False)
        self._move(joints, [c + d for c, d in zip(current, deltas, strict=True)], min(1.0, max(0.0, fractionMaxSpeed)))

    def _move(self, joints: list[str], targets: list[float], fraction: float) -> None:
        motion_id, task = self.state.start_task("setAngles", joints)
        self.state.command(joints, targets, [fraction * LIMITS[j][2] for j in joints])
        self.state.end_task(motion_id)  # reactive: nothing to wait for, later commands replace it

    @qi.bind(qi.Void, (qi.Dynamic, qi.Dynamic, qi.Float))
    def angleInterpolationWithSpeed(self, names, targetAngles, maxSpeedFraction):  # noqa: N802, N803
        """Blocking: go to ``targetAngles`` at ``maxSpeedFraction`` of the maximum speed."""
        joints = expand(names)
        targets = [clamp(j, a) for j, a in zip(joints, per_joint(targetAngles, joints, "targetAngles"), strict=True)]
        fraction = min(1.0, max(0.0, float(maxSpeedFraction)))
        if fraction <= 0.0:
            raise RuntimeError("ALMotion: maxSpeedFraction must be > 0")
        motion_id, task = self.state.start_task("angleInterpolationWithSpeed", joints)
        try:
            self.state.command(joints, targets, [fraction * LIMITS[j][2] for j in joints])
            self._wait(task, joints)
        finally:
            self.state.end_task(motion_id)

    @qi.bind(qi.Void, (qi.Dynamic, qi.Dynamic, qi.Dynamic, qi.Bool))
    def angleInterpolation(self, names, angleLists, timeLists, isAbsolute):  # noqa: N802, N803
        """Blocking timed motion: joint j reaches ``angleLists[j][k]`` at ``timeLists[j][k]`` s.

        As NAOqi takes them: one joint with a number or a list of angles and times; several joints
        with one number each, or one list each. Times must be positive and increasing. Angles are
        clamped to the limits, and a joint asked to move faster than its maximum velocity moves at
        that velocity and arrives late."""
        joints = expand(names)
        angles, times = _knots(joints, angleLists, "angleLists"), _knots(joints, timeLists, "timeLists")
        for joint, a, t in zip(joints, angles, times, strict=True):
            if len(a) != len(t):
                raise RuntimeError(f"ALMotion: {joint} has {len(a)} angles but {len(t)} times")
            if t[0] <= 0 or any(later <= earlier for earlier, later in itertools.pairwise(t)):
                raise RuntimeError(f"ALMotion: the times of {joint} must be positive and increasing, got {t}")
        start = self.state.get(joints, sensors=False)
        knots = [
            ([0.0, *t], [s, *(clamp(j, v if isAbsolute else s + v) for v in a)])
            for j, s, a, t in zip(joints, start, angles, times, strict=True)
        ]
        self._clipped(joints, knots)
        motion_id, task = self.state.start_task("angleInterpolation", joints)
        try:
            began, end = time.monotonic(), max(t[-1] for t, _ in knots)
            full_speed = [LIMITS[j][2] for j in joints]
            while not task.killed.is_set():
                now = time.monotonic() - began
                self.state.command(joints, [float(np.interp(now, t, a)) for t, a in knots], full_speed)
                if now >= end:
                    break
                time.sleep(TICK_S)
            self._wait(task, joints)
        finally:
            self.state.end_task(motion_id)

    def _clipped(self, joints: list[str], knots: list[tuple[list[float], list[float]]]) -> None:
        """As NAOqi's safety does: a chain asked to move faster than its joints can is clipped, and
        ChainVelocityClipped says which (the chain and the joint that asked for too much)."""
        for joint, (t, a) in zip(joints, knots, strict=True):
            asked, limit = float(np.max(np.abs(np.diff(a) / np.diff(t)))), self.state.top_speed(joint)
            if asked > limit:
                chain = next(name for name, members in CHAINS.items() if joint in members)
                self.state.raise_event(VELOCITY_CLIPPED_EVENT, [chain, joint, asked, limit])

    # --- reflexes ------------------------------------------------------------------------------

    @qi.bind(qi.Bool, (qi.String,))
    def getExternalCollisionProtectionEnabled(self, pChainName):  # noqa: N802, N803
        with self.state.lock:
            return self.state.collision_protection[_protected(pChainName)]

    @qi.bind(qi.Void, (qi.String, qi.Bool))
    def setExternalCollisionProtectionEnabled(self, pChainName, pEnable):  # noqa: N802, N803
        with self.state.lock:
            self.state.collision_protection[_protected(pChainName)] = bool(pEnable)

    @qi.bind(qi.Bool, ())
    def getSmartStiffnessEnabled(self):  # noqa: N802
        return self.state.smart_stiffness

    @qi.bind(qi.Void, (qi.Bool,))
    def setSmartStiffnessEnabled(self, pEnable):  # noqa: N802, N803
        self.state.smart_stiffness = bool(pEnable)

    @qi.bind(qi.Bool, ())
    def getFallManagerEnabled(self):  # noqa: N802
        return self.state.fall_manager

    @qi.bind(qi.Void, (qi.Bool,))
    def setFallManagerEnabled(self, pEnable):  # noqa: N802, N803
        self.state.fall_manager = bool(pEnable)

    def _wait(self, task: Task, joints: list[str]) -> None:
        while not task.killed.is_set() and not self.state.arrived(joints):
            time.sleep(TICK_S)

    # --- stiffness -----------------------------------------------------------------------------

    @qi.bind(qi.List(qi.Float), (qi.Dynamic,))
    def getStiffnesses(self, names):  # noqa: N802
        with self.state.lock:
            return [self.state.stiffness[n] for n in expand(names)]

    @qi.bind(qi.Void, (qi.Dynamic, qi.Dynamic))
    def setStiffnesses(self, names, stiffnesses):  # noqa: N802
        joints = expand(names)
        self.state.set_stiffness(joints, per_joint(stiffnesses, joints, "stiffnesses"))

    @qi.bind(qi.Void, (qi.Dynamic, qi.Dynamic, qi.Dynamic))
    def stiffnessInterpolation(self, names, stiffnessLists, timeLists):  # noqa: N802, N803
        """Blocking: stiffness ramps linearly to each value at each time."""
        joints = expand(names)
        values = _knots(joints, stiffnessLists, "stiffnessLists", shared=True)
        times = _knots(joints, timeLists, "timeLists", shared=True)
        with self.state.lock:
            start = [self.state.stiffness[j] for j in joints]
        began, end = time.monotonic(), max(t[-1] for t in times)
        while True:
            now = time.monotonic() - began
            current = [float(np.interp(now, [0.0, *t], [s, *v])) for s, v, t in zip(start, values, times, strict=True)]
            self.state.set_stiffness(joints, current)
            if now >= end:
                return
            time.sleep(TICK_S)

    @qi.bind(qi.Void, ())
    def wakeUp(self):  # noqa: N802
        """Stiffen every joint and stand (StandInit)."""
        self.state.set_stiffness(BODY, [1.0] * len(BODY))
        self.angleInterpolationWithSpeed(BODY, [POSTURES["StandInit"][j] for j in BODY], 0.3)

    @qi.bind(qi.Void, ())
    def rest(self):
        """Go to the rest posture (Crouch), then let every joint go."""
        self.angleInterpolationWithSpeed(BODY, [POSTURES["Crouch"][j] for j in BODY], 0.3)
        self.state.set_stiffness(BODY, [0.0] * len(BODY))

    @qi.bind(qi.Bool, ())
    def robotIsWakeUp(self):  # noqa: N802
        with self.state.lock:
            return any(value > 0.0 for value in self.state.stiffness.values())

    # --- tasks ---------------------------------------------------------------------------------

    @qi.bind(qi.List(qi.List(qi.Dynamic)), ())
    def getTaskList(self):  # noqa: N802
        """[[task name, motion id]] of the motions running now."""
        with self.state.lock:
            return [[task.name, motion_id] for motion_id, task in self.state.tasks.items()]

    @qi.bind(qi.Bool, (qi.Int32,))
    def killTask(self, motionId):  # noqa: N802, N803
        with self.state.lock:
            task = self.state.tasks.get(motionId)
        if task is None:
            return False
        task.killed.set()
        task.done.wait(2.0)
        self.state.hold(task.joints)
        return True

    @qi.bind(qi.Void, (qi.Dynamic,))
    def killTasksUsingResources(self, names):  # noqa: N802
        joints = set(expand(names))
        with self.state.lock:
            tasks = [task for task in self.state.tasks.values() if task.joints & joints]
        for task in tasks:
            task.killed.set()
        for task in tasks:
            task.done.wait(2.0)
        self.state.hold(joints)

    @qi.bind(qi.Void, ())
    def killAll(self):  # noqa: N802
        self.killTasksUsingResources(BODY)

    @qi.bind(qi.String, ())
    def getSummary(self):  # noqa: N802
        """A table of every joint's stiffness, command and sensed angle, and the running tasks."""
        with self.state.lock:
            lines = ["Protection: off", "", "  Joint name     Stiffness   Command    Sensor"]
            for name in BODY:
                lines.append(
                    f"  {name:<14} {self.state.stiffness[name]:>8.2f} {self.state.commands[name]:>10.4f}"
                    f" {self.state.angles[name]:>9.4f}"
                )
            lines += ["", "Tasks"] + [f"  {t.name} (id {i})" for i, t in self.state.tasks.items()]
        return "\n".join(lines)


def _protected(chain: str) -> str:
    """A chain external collision protection covers (the arms); RuntimeError, as NAOqi, otherwise."""
    if chain not in ("LArm", "RArm"):
        raise RuntimeError(f"ALMotion: external collision protection has no chain {chain!r}")
    return chain


def _knots(joints: list[str], values, what: str, shared: bool = False) -> list[list[float]]:
    """angleLists / timeLists in any of NAOqi's shapes → one list of numbers per joint. With
    ``shared``, a number or one list of numbers serves every joint (as times and stiffnesses may)."""
    if isinstance(values, int | float):
        values = [values]
    if not isinstance(values, list) or not values:
        raise RuntimeError(f"ALMotion: {what} must be a number or a list, got {values!r}")
    if (len(joints) == 1 or shared) and all(isinstance(v, int | float) for v in values):
        return [[float(v) for v in values] for _ in joints]
    if len(values) != len(joints):
        raise RuntimeError(f"ALMotion: {what} needs one entry per joint ({len(joints)}), got {len(values)}")
    rows = [v if isinstance(v, list) else [v] for v in values]
    if not all(row and all(isinstance(x, int | float) for x in row) for row in rows):
        raise RuntimeError(f"ALMotion: {what} must hold numbers, got {values!r}")
    return [[float(x) for x in row] for row in rows]


@qi.multiThreaded()  # as ALMotion
class ALRobotPosture:
    def __init__(self, motion: ALMotion) -> None:
        self.motion = motion
        self.current = "StandInit"

    @qi.bind(qi.List(qi.String), ())
    def getPostureList(self):  # noqa: N802
        return sorted(POSTURES)

    @qi.bind(qi.String, ())
    def getPosture(self):  # noqa: N802
        return self.current

    @qi.bind(qi.Bool, (qi.String, qi.Float))
    def goToPosture(self, postureName, maxSpeedFraction):  # noqa: N802, N803
        """Blocking; stiffens the body first; False for an unknown posture (as NAOqi answers)."""
        if postureName not in POSTURES:
            return False
        self.motion.state.set_stiffness(BODY, [1.0] * len(BODY))
        self.motion.angleInterpolationWithSpeed(BODY, [POSTURES[postureName][j] for j in BODY], maxSpeedFraction)
        self.current = postureName
        return True


class Subscriber:
    """What ALMemory.subscriber answers: its ``signal`` fires with the event's value."""

    def __init__(self) -> None:
        self.signal = qi.Signal("m")


@qi.multiThreaded()  # as ALMotion
class ALMemory:
    def __init__(self, state: RobotState) -> None:
        self.state = state

    @qi.bind(qi.Dynamic, (qi.String,))
    def getData(self, key):  # noqa: N802
        for name in BODY:
            if key == SENSOR_KEY.format(name):
                return self.state.get([name])[0]
            if key == ACTUATOR_KEY.format(name):
                return self.state.get([name], sensors=False)[0]
            if key == STIFFNESS_KEY.format(name):
                with self.state.lock:
                    return self.state.stiffness[name]
            if key == TEMPERATURE_KEY.format(name):
                with self.state.lock:
                    return self.state.temperatures[name]
        if key in self.state.memory:
            return self.state.memory[key]
        raise RuntimeError(f"ALMemory::getData: there is no data for key {key!r}")

    @qi.bind(qi.List(qi.Dynamic), (qi.List(qi.String),))
    def getListData(self, keys):  # noqa: N802
        return [self.getData(key) for key in keys]

    @qi.bind(qi.Void, (qi.String, qi.Dynamic))
    def insertData(self, key, value):  # noqa: N802
        self.state.memory[key] = value

    @qi.bind(qi.Void, (qi.String, qi.Dynamic))
    def raiseEvent(self, name, value):  # noqa: N802
        self.state.raise_event(name, value)

    @qi.bind(qi.Object, (qi.String,))
    def subscriber(self, eventName):  # noqa: N803
        subscriber = Subscriber()
        self.state.listeners.setdefault(eventName, []).append(subscriber.signal)
        return subscriber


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


@qi.multiThreaded()  # as ALMotion
class ALSystem:
    def __init__(self, name: str, version: str) -> None:
        self.name, self.version = name, version

    @qi.bind(qi.String, ())
    def robotName(self):  # noqa: N802
        return self.name

    @qi.bind(qi.String, ())
    def systemVersion(self):  # noqa: N802
        return self.version


class ALBattery:
    @qi.bind(qi.Int32, ())
    def getBatteryCharge(self):  # noqa: N802
        return 87  # percent; a virtual robot is never charging nor running down


class ALAutonomousLife:
    """A robot the teacher guides must not look around by itself: teachbench reads this state."""

    def __init__(self) -> None:
        self.state = "disabled"

    @qi.bind(qi.String, ())
    def getState(self):  # noqa: N802
        return self.state

    @qi.bind(qi.Void, (qi.String,))
    def setState(self, state):  # noqa: N802
        if state not in ("solitary", "interactive", "disabled", "safeguard"):
            raise RuntimeError(f"ALAutonomousLife::setState: unknown state {state!r}")
        self.state = state


class VirtualPepperHand:
    """The teacher's hand: guides a compliant arm through a synthetic demonstration, turns the head,
    moves the cube, touches a hand's back.

    The demonstrations are planned when the robot starts, so that guiding costs the robot's process
    no computing while a recording samples it (a busy process answers getAngles late).
    """

    def __init__(self, state: RobotState) -> None:
        self.state = state
        rng = np.random.default_rng(0)
        self.paths = {
            arm: {
                p: kinesthetic_demo(rng, arm, rest_posture(arm), q, state.scene)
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
            self.state.guide(names, sample)
            time.sleep(max(0.0, began + (k + 1) / DEMO_RATE_HZ - time.monotonic()))
        return float(len(path) / DEMO_RATE_HZ)

    @qi.bind(qi.Void, (qi.Float, qi.Float))
    def turnHead(self, pitch, yaw):  # noqa: N802
        """Set the head where it looks (as if the head were turned by hand), within its limits."""
        with self.state.lock:
            for name, value in (("HeadPitch", pitch), ("HeadYaw", yaw)):
                self.state.angles[name] = self.state.commands[name] = self.state.targets[name] = clamp(name, value)

    @qi.bind(qi.Void, (qi.String, qi.Bool))
    def holdArm(self, arm, hold):  # noqa: N802
        """Hold a stiff arm still (or let it go): a motion on it then runs until it is killed."""
        with self.state.lock:
            joints = set(CHAINS[ARM_CHAIN[arm]])
            self.state.held = self.state.held | joints if hold else self.state.held - joints

    @qi.bind(qi.Float, (qi.String,))
    def graspErrorMm(self, arm):  # noqa: N802
        """The simulated world's truth: how far (mm) the arm's grasp point is from the mark's
        centre now (a bench's measure; nothing the bridge or the server can read)."""
        joints = np.array(self.state.get(arm_joint_names(arm)))
        hand = arm_fk(arm, joints[None], self.state.scene.truth)[0][0]
        return float(1000 * np.linalg.norm(hand - wb.mark_centre(self.state.cube_xy)))

    @qi.bind(qi.Void, (qi.String, qi.Float))
    def setTemperature(self, joint, celsius):  # noqa: N802
        """What a motor's sensor reads (°C): one that has worked hard runs hot."""
        if joint not in BODY:
            raise RuntimeError(f"no joint {joint!r}")
        with self.state.lock:
            self.state.temperatures[joint] = float(celsius)

    @qi.bind(qi.Void, (qi.String,))
    def touchHandBack(self, arm):  # noqa: N802
        """A tap on the back of the hand: the touch event with 1.0, then 0.0 on release."""
        self.state.raise_event(TOUCH_EVENTS[arm], 1.0)
        time.sleep(0.1)  # a fingertip rests on the sensor for a moment
        self.state.raise_event(TOUCH_EVENTS[arm], 0.0)


def guide_when_compliant(state: RobotState, hand: VirtualPepperHand, stop: threading.Event) -> None:
    """Stand in for the teacher: whenever an arm goes compliant, guide it to the next placement."""
    turn = dict.fromkeys(ARMS, 0)
    while not stop.is_set():
        for arm in ARMS:
            chain = CHAINS[ARM_CHAIN[arm]]
            with state.lock:
                compliant = all(state.stiffness[n] == 0.0 for n in chain)
            if compliant:
                time.sleep(1.0)  # the teacher takes hold of the arm
                placements = _side(arm)
                hand.guide(arm, placements[turn[arm] % len(placements)])
                turn[arm] += 1
                # The teacher lets go only when the arm is made stiff again.
                while not stop.is_set() and all(state.stiffness[n] == 0.0 for n in chain):
                    time.sleep(0.1)
        time.sleep(0.1)


def _side(arm: str) -> list[int]:
    return wb.side_placements(arm)  # type: ignore[arg-type]


def serve(
    url: str = "tcp://127.0.0.1:9559",
    refuse_compliance: bool = False,
    body_type: str = "juliette",
    login: RobotLogin | None = None,
    execution: ExecutionErrors | None = None,
) -> tuple[qi.Session, RobotState, VirtualPepperHand]:
    """Start the services on ``url``; returns the session (close it to stop), the state and the hand.
    ``refuse_compliance``: the arms stay stiff (COMPLIANCE_FLOOR) whatever is asked, as on a NAOqi 2.9
    robot whose safety reflexes stay on; ``body_type``: what ALMemory's RobotConfig/Body/Type says
    (Pepper is "juliette"; "nao" plays the wrong robot). A ``tcps://`` url plays NAOqi 2.9: TLS with
    a self-signed certificate and ``login`` the one account, in front of services on loopback."""
    state = RobotState(refuse_compliance=refuse_compliance, execution=execution)
    state.memory[BODY_TYPE_KEY] = body_type
    hand = VirtualPepperHand(state)
    motion = ALMotion(state)
    session = qi.Session()
    secure, host, port = parse_endpoint(url)
    if secure and login is None:
        raise ValueError(f"a NAOqi 2.9 robot on {url} needs a login")
    session.listenStandalone("tcp://127.0.0.1:0" if secure else url)
    for name, service in (
        ("ALMotion", motion),
        ("ALRobotPosture", ALRobotPosture(motion)),
        ("ALMemory", ALMemory(state)),
        ("ALVideoDevice", ALVideoDevice(state)),
        ("ALSystem", ALSystem("virtual-pepper", NAOQI_29_VERSION if secure else NAOQI_VERSION)),
        ("ALBattery", ALBattery()),
        ("ALAutonomousLife", ALAutonomousLife()),
        ("VirtualPepperHand", hand),
    ):
        session.registerService(name, service)
    if secure and login is not None:
        # The front opens once every service is there, as a robot's port opens once NAOqi is up.
        _, backend_host, backend_port = parse_endpoint(session.endpoints()[0])
        session.front = LoginFront(host, port, (backend_host, backend_port), login)
    return session, state, hand
