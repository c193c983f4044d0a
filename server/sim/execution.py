"""How a physical Pepper's arm misses its command while it moves under its own power.

A kinesthetic demo never shows these: the teacher's hand holds the arm. A run does. Three effects,
drawn per robot from a seed (``--execution-errors``), as the simulated robot's truth (the planner
and the learner never read them; they learn them from runs):

- **sag under gravity**: a position-controlled joint settles short of its command by the load's
  torque over its stiffness. The load's torque on each joint is a smooth function of the posture
  (the upper arm's and forearm's weight about the shoulder and elbow axes); a few mrad at the
  shoulder at stiffness 1, proportionally more at lower stiffness;
- **backlash**: the gears' play; a joint stops short of its command by half the play, on the side
  it came from;
- **velocity clipping**: NAOqi's safety slows a joint asked to move faster than its reflex limit
  (a fraction of its top speed); the motion then arrives late (ChainVelocityClipped).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.robot.kinematics import ARMS, Arm
from server.robot.robot_model import seed_or_none

JOINTS = ("ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll", "WristYaw")
# The largest sag (rad, at stiffness 1) of each joint under the arm's own weight, and the largest
# play: the shoulder carries the whole arm, the wrist almost nothing.
SAG_SIZE = np.array([0.010, 0.006, 0.003, 0.006, 0.001])
BACKLASH_SIZE = np.array([0.003, 0.002, 0.002, 0.002, 0.001])
REFLEX_SPEED = (0.8, 0.95)  # the reflex limit's range, as a fraction of a joint's top speed


@dataclass(frozen=True)
class ExecutionErrors:
    """One robot's execution errors: per arm, sag gains ``(5,3)`` (how each joint's load depends on
    the posture), backlash ``(5,)`` rad of play, and the reflex speed limit (fraction of top speed)."""

    sag: dict[str, np.ndarray]
    backlash: dict[str, np.ndarray]
    reflex_speed: float

    @classmethod
    def random(cls, seed: int) -> ExecutionErrors:
        rng = np.random.default_rng(seed)
        sag: dict[str, np.ndarray] = {}
        play: dict[str, np.ndarray] = {}
        for arm in ARMS:
            # Each joint's load: a cos/sin mix of the shoulder pitch (the arm's lever against
            # gravity) and the elbow roll (the forearm's), scaled to at most SAG_SIZE.
            mix = rng.uniform(-1.0, 1.0, (5, 3))
            sag[arm] = mix / np.abs(mix).sum(axis=1, keepdims=True) * (SAG_SIZE * rng.uniform(0.7, 1.0, 5))[:, None]
            play[arm] = BACKLASH_SIZE * rng.uniform(0.5, 1.0, 5)
        return cls(sag, play, float(rng.uniform(*REFLEX_SPEED)))

    def settled(self, arm: Arm, command: np.ndarray, direction: np.ndarray, stiffness: float = 1.0) -> np.ndarray:
        """``(5,)`` where the arm's joints come to rest for ``command`` ``(5,)`` (the reported
        angles' frame), having last moved in ``direction`` ``(5,)`` (its sign per joint; 0: not
        moved), at ``stiffness`` (0..1; 0: limp, so nothing holds it: no error is defined)."""
        command = np.asarray(command, float)
        if stiffness <= 0:
            return command
        load = np.array([np.cos(command[0]), np.sin(command[0]), np.cos(command[0] + command[3])])
        sag = self.sag[arm] @ load / stiffness
        return command + sag - np.sign(direction) * self.backlash[arm] / 2


def execution_errors(choice: str | int | None) -> ExecutionErrors | None:
    """What ``--execution-errors`` means: ``none`` (or None) an arm that reaches its command
    exactly, a number a robot drawn with that seed."""
    seed = seed_or_none(choice, "execution errors")
    return None if seed is None else ExecutionErrors.random(seed)
