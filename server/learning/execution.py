"""What runs on the robot teach: how its arm misses the command it is sent, and the command that
lands where the plan meant.

A kinesthetic demo is made with the teacher's hand holding the arm, so it never shows what a
Pepper adds when it moves on its own: its joints sag under the arm's weight at the stiffness it
runs with, and the gears' play leaves each joint short on the side it came from. A run shows both:
the bridge sends a trajectory and reads the encoders back once the arm has settled. Their
difference at the end, ``reached − commanded``, is learnt per arm and joint as a function of the
commanded posture (the gravity load's lever arms: sines and cosines of the shoulder and elbow
angles) and of the direction each joint last moved (the play), by Bayesian linear regression
(scikit-learn's BayesianRidge: the evidence sets how much to trust a handful of runs, and the
posterior gives each correction its uncertainty). Predict then sends ``plan + correction(plan)``,
``correction = −error``, blended in along the trajectory so that its start is untouched.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from server.robot.kinematics import Arm, arm_joint_names

if TYPE_CHECKING:
    from sklearn.linear_model import BayesianRidge


def execution_features(command: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """``(N,13)`` for commanded end postures ``(N,5)`` and their last motion's direction ``(N,5)``:
    sin and cos of the shoulder pitch, the shoulder roll, the elbow roll and shoulder pitch + elbow
    roll (what the arm's weight pulls with), and the sign of each joint's last motion."""
    command = np.atleast_2d(np.asarray(command, float))
    angles = np.column_stack([command[:, 0], command[:, 1], command[:, 3], command[:, 0] + command[:, 3]])
    return np.column_stack([np.sin(angles), np.cos(angles), np.sign(np.atleast_2d(direction))])


def end_direction(trajectory: np.ndarray) -> np.ndarray:
    """``(5,)`` the sign of each joint's last motion along ``trajectory`` ``(S,5)`` (0: it did not
    move on its way there)."""
    steps = np.diff(np.asarray(trajectory, float), axis=0)
    out = np.zeros(steps.shape[1])
    for j in range(steps.shape[1]):
        moved = np.flatnonzero(np.abs(steps[:, j]) > 1e-9)
        out[j] = np.sign(steps[moved[-1], j]) if len(moved) else 0.0
    return out


@dataclass
class ExecutionCorrection:
    """One arm's learnt execution error: a BayesianRidge per joint over ``execution_features``."""

    arm: Arm
    runs: int
    models: list[BayesianRidge]

    def error(self, command: np.ndarray, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(5,)`` the expected ``reached − commanded`` at ``command`` ``(5,)`` and its standard
        deviation ``(5,)`` (rad)."""
        features = execution_features(command, direction)
        mean, std = zip(*(m.predict(features, return_std=True) for m in self.models), strict=True)
        return np.array([v[0] for v in mean]), np.array([v[0] for v in std])

    def corrected(self, trajectory: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``trajectory`` ``(S,5)`` with the correction for its end blended in from nothing at its
        start to all of it at its end; and that correction and its uncertainty ``(5,)``, ``(5,)``."""
        trajectory = np.asarray(trajectory, float)
        error, std = self.error(trajectory[-1], end_direction(trajectory))
        ramp = np.linspace(0.0, 1.0, len(trajectory))[:, None]
        return trajectory - ramp * error, -error, std

    def summary(self, trajectory: np.ndarray) -> dict:
        """What the Robot page shows with a plan: the correction at its end, per joint (mrad)."""
        _, correction, std = self.corrected(trajectory)
        return {
            "runs": self.runs,
            "joints": list(arm_joint_names(self.arm)),
            "correction_mrad": (1000 * correction).round(2).tolist(),
            "std_mrad": (1000 * std).round(2).tolist(),
        }


def fit_execution_correction(
    arm: Arm, commanded: np.ndarray, reached: np.ndarray, directions: np.ndarray
) -> ExecutionCorrection | None:
    """The arm's correction from ``R`` runs: commanded end postures ``(R,5)``, the postures read
    back once the arm settled ``(R,5)`` and the direction each joint last moved ``(R,5)``; None
    without runs."""
    from sklearn.linear_model import BayesianRidge  # scikit-learn: where a correction is fitted

    commanded, reached = np.asarray(commanded, float), np.asarray(reached, float)
    if len(commanded) == 0:
        return None
    features = execution_features(commanded, directions)
    errors = reached - commanded
    models = []
    for joint in range(errors.shape[1]):
        # Priors for a handful of runs: the noise precision starts at that of the encoders' 0.1 mrad
        # read-back, the weights' at that of a few-mrad error; the evidence refines both.
        model = BayesianRidge(alpha_init=1e8, lambda_init=1e5, compute_score=False)
        models.append(model.fit(features, errors[:, joint]))
    return ExecutionCorrection(arm, len(commanded), models)
