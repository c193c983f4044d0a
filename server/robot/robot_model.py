"""One physical Pepper's kinematic model: the URDF plus how this robot differs from it.

A real Pepper is not its URDF: its encoders read each joint a little off (a zero offset), its
upper arms and forearms are a few millimetres longer or shorter than published, and the mouth
camera sits a degree or two off its nominal mount with a focal length a little off the spec.
``RobotModel`` names those deviations; ``URDF_MODEL`` is the robot exactly as the URDF says. The
simulation uses one as the robot's truth; calibration estimates one from the taught targets; the
planners use the estimate (or the URDF).

Conventions: a joint's true angle is the angle its encoder reports plus the offset; a length
delta moves the elbow (upper arm) or the wrist (forearm) along the link; the mount rotation is
applied after the nominal mount (roll, pitch, yaw about the camera frame's own axes); the focal
length is the nominal one times ``1 + focal``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

Group = Literal["left", "right", "camera"]

_ARM_JOINTS = ("ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll", "WristYaw")


@dataclass(frozen=True)
class Parameter:
    name: str
    group: Group
    unit: Literal["rad", "m", "scale"]
    size: float  # the largest deviation of this kind a real robot shows (issue #26's ranges)
    description: str


def _arm_parameters(arm: Literal["left", "right"]) -> list[Parameter]:
    prefix = "L" if arm == "left" else "R"
    joints = [
        Parameter(f"{prefix}{j}", arm, "rad", 0.035, f"{prefix}{j} encoder zero offset (true = read + offset)")
        for j in _ARM_JOINTS
    ]
    return [
        *joints,
        Parameter(f"{arm}_upper_arm", arm, "m", 0.005, f"{arm} upper arm length − URDF (shoulder → elbow)"),
        Parameter(f"{arm}_forearm", arm, "m", 0.005, f"{arm} forearm length − URDF (elbow → wrist)"),
    ]


PARAMETERS: tuple[Parameter, ...] = (
    *_arm_parameters("left"),
    *_arm_parameters("right"),
    Parameter("camera_roll", "camera", "rad", 0.035, "mouth camera mount roll − URDF"),
    Parameter("camera_pitch", "camera", "rad", 0.035, "mouth camera mount pitch − URDF"),
    Parameter("camera_yaw", "camera", "rad", 0.035, "mouth camera mount yaw − URDF"),
    Parameter("focal", "camera", "scale", 0.02, "mouth camera focal length / spec − 1"),
)
PARAMETER_NAMES: tuple[str, ...] = tuple(p.name for p in PARAMETERS)
_INDEX = {name: i for i, name in enumerate(PARAMETER_NAMES)}


@dataclass(frozen=True)
class RobotModel:
    """Deviations from the URDF, one per ``PARAMETERS`` entry, in that order (all zero: the URDF).

    Frozen and hashable, so kinematic chains can be cached per robot.
    """

    deviations: tuple[float, ...] = (0.0,) * len(PARAMETERS)

    def __post_init__(self) -> None:
        if len(self.deviations) != len(PARAMETERS):
            raise ValueError(f"a robot model has {len(PARAMETERS)} deviations, got {len(self.deviations)}")
        if not all(np.isfinite(self.deviations)):
            raise ValueError("robot model deviations must be finite numbers")

    @classmethod
    def from_vector(cls, vector: np.ndarray) -> RobotModel:
        return cls(tuple(float(v) for v in np.asarray(vector, float)))

    @property
    def vector(self) -> np.ndarray:
        """``(P,)`` the deviations in ``PARAMETERS`` order."""
        return np.array(self.deviations)

    def value(self, name: str) -> float:
        return self.deviations[_INDEX[name]]

    @property
    def is_urdf(self) -> bool:
        return not any(self.deviations)

    def joint_offsets(self, arm: Literal["left", "right"]) -> np.ndarray:
        """``(5,)`` the arm's encoder offsets in trajectory order."""
        prefix = "L" if arm == "left" else "R"
        return np.array([self.value(prefix + j) for j in _ARM_JOINTS])

    def link_deltas(self, arm: Literal["left", "right"]) -> tuple[float, float]:
        """(upper arm, forearm) length deltas in metres."""
        return self.value(f"{arm}_upper_arm"), self.value(f"{arm}_forearm")

    @property
    def camera_mount_rpy(self) -> np.ndarray:
        return np.array([self.value("camera_roll"), self.value("camera_pitch"), self.value("camera_yaw")])

    @property
    def focal_scale(self) -> float:
        return 1.0 + self.value("focal")

    def as_dict(self) -> dict[str, float]:
        return dict(zip(PARAMETER_NAMES, self.deviations, strict=True))

    @classmethod
    def from_dict(cls, values: dict[str, float]) -> RobotModel:
        """From ``{name: deviation}``; names left out are zero, unknown names a ValueError."""
        unknown = sorted(set(values) - set(PARAMETER_NAMES))
        if unknown:
            raise ValueError(f"unknown robot model parameters: {', '.join(unknown)}")
        return cls(tuple(float(values.get(name, 0.0)) for name in PARAMETER_NAMES))

    @classmethod
    def random(cls, seed: int) -> RobotModel:
        """A plausible real robot: each deviation uniform within ±its ``size``."""
        rng = np.random.default_rng(seed)
        return cls.from_vector(np.array([rng.uniform(-p.size, p.size) for p in PARAMETERS]))


URDF_MODEL = RobotModel()


def seed_or_none(choice: str | int | None, what: str) -> int | None:
    """An option that is ``none`` (or None) or a seed ≥ 0 (``--robot-errors``,
    ``--execution-errors``); ValueError naming ``what`` otherwise."""
    if choice is None or str(choice).strip().lower() == "none":
        return None
    try:
        seed = int(choice)
    except ValueError:
        raise ValueError(f"{what} must be 'none' or a seed (a whole number), got {choice!r}") from None
    if seed < 0:
        raise ValueError(f"a {what} seed is ≥ 0, got {seed}")
    return seed


def robot_errors(choice: str | int | None) -> RobotModel:
    """What ``--robot-errors`` means: ``none`` (or None) the URDF-exact robot, a number a random
    robot drawn with that seed (``RobotModel.random``)."""
    seed = seed_or_none(choice, "robot errors")
    return URDF_MODEL if seed is None else RobotModel.random(seed)
