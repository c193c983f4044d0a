"""Predict: the hand selector picks the arm, that arm's serving generator (the accepted one, else
the newest not rejected) makes the trajectory from the observation and the arm's current joints
(its final posture refined onto the seen mark when the model was trained to be), and the safety
filter checks it."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from server.formats import validate_joint_array, validate_observation
from server.learning.safety import check_trajectory
from server.robot.camera import CameraModel
from server.robot.kinematics import ARMS, Arm
from server.trained import serving_policy, serving_selector
from storage.artifacts import ArtifactStore


@dataclass
class Prediction:
    arm: Arm
    trajectory: np.ndarray  # (S,5), after the safety filter
    duration_s: float
    safety: dict[str, Any]
    generator_id: int
    selector_id: int


def predict(
    session: Session, artifacts: ArtifactStore, observation: dict[str, float], joints: dict[str, Any]
) -> Prediction:
    """``observation`` {cx, cy, head_pitch, head_yaw}, ``joints`` {left, right: (5,)} → Prediction.

    FormatError for a bad observation or posture; ``server.trained.NoModel`` before training."""
    seen = validate_observation(observation, "observation")
    current = {arm: validate_joint_array(arm, [joints[arm]], f"{arm}_joints")[0] for arm in ARMS}
    row = np.array([[seen.cx, seen.cy, seen.head_pitch, seen.head_yaw]])
    selector, selector_row = serving_selector(session, artifacts)
    arm: Arm = ARMS[int(selector.predict(row)[0])]
    policy, generator_row = serving_policy(session, artifacts, arm)
    waypoints = policy.plan(row, current[arm][None], CameraModel())[0]
    safe, report = check_trajectory(arm, waypoints, policy.duration_s)
    return Prediction(arm, safe, report.duration_s, report.as_dict(), generator_row.id, selector_row.id)
