"""Shared fixtures: expensive robot set-ups are computed once per test session."""

from __future__ import annotations

import numpy as np
import pytest

from server.robot import workbench as wb
from server.robot.demonstrator import solve_grasp_postures
from server.robot.kinematics import ARMS
from server.robot.sim import Scene


def side_placements(arm: str) -> list[int]:
    return [p for p in range(len(wb.PLACEMENTS)) if wb.arm_for_side(wb.PLACEMENTS[p][1]) == arm]


@pytest.fixture(scope="session")
def grasp_postures() -> dict[str, dict[int, np.ndarray]]:
    """J_T for every placement, per arm (the demonstrator's IK)."""
    return {arm: solve_grasp_postures(arm, side_placements(arm)) for arm in ARMS}


@pytest.fixture(scope="session")
def scene():
    with Scene() as s:
        yield s
