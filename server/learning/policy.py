"""What predict serves for one arm: a generator with its input mode, timing and (optionally) the
final-posture refinement, turning camera observations into trajectories. Apart from the metrics
(``evaluate``) and the bench maps (``coverage``), which both act through it."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.learning.dataset import InputMode, observation_features
from server.learning.methods import TrajectoryGenerator
from server.learning.refine import refine_trajectory
from server.robot.camera import CameraModel
from server.robot.kinematics import Arm


@dataclass
class ArmPolicy:
    """What acting needs per arm: the generator, its input mode, the template's timing and, when
    the final posture is refined onto the seen mark, the teacher's grasp offset ``(3,)``."""

    arm: Arm
    generator: TrajectoryGenerator
    mode: InputMode
    duration_s: float
    grasp_offset: np.ndarray | None = None

    def plan(self, observations: np.ndarray, starts: np.ndarray, camera: CameraModel) -> np.ndarray:
        """Trajectories ``(N,S,5)`` for observations ``(N,4)`` (Cx, Cy, Hp, Hy) from ``starts``
        ``(N,5)``: generated, started where the arm is, refined when the policy says so."""
        observations, starts = np.atleast_2d(observations), np.atleast_2d(starts)
        inputs = np.concatenate([observation_features(observations, self.mode, camera), starts], axis=1)
        planned = self.generator.generate(inputs.astype(np.float32)).astype(float)
        planned[:, 0] = starts  # the robot is where it is: play from the measured posture
        if self.grasp_offset is None:
            return planned
        seen = observation_features(observations, "bench", camera)
        return np.stack(
            [refine_trajectory(self.arm, p, xy, self.grasp_offset) for p, xy in zip(planned, seen, strict=True)]
        )
