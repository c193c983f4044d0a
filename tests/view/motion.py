"""The issue's measures of a taught motion being an arm's: no staircase, no spike, no jerk."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.view.shown import RECORD_RATE_HZ
from server.view.view import teaching_limits

MOVING_RAD_S = 0.05  # a joint faster than this is moving


@dataclass
class MotionShape:
    moving_pairs: int  # consecutive sample pairs next to motion
    identical_fraction: float  # of those, how many are the same sample twice (a staircase's holds)
    step_over_limit: float  # the largest step over the joint's speed limit / rate (≤ 1: within it)
    speed_jump_over_limit: float  # the largest change of speed over acceleration limit / rate


def motion_shape(arm: str, samples: np.ndarray, rate_hz: float = RECORD_RATE_HZ) -> MotionShape:
    """Measures of samples ``(T,5)`` recorded at ``rate_hz``."""
    velocity, acceleration, _ = teaching_limits(arm)  # type: ignore[arg-type]
    steps = np.diff(samples, axis=0)  # (T-1,5)
    speed = np.abs(steps).max(axis=1) * rate_hz
    # A pair is next to motion when it or a neighbour moves: the hold in a staircase's tread is.
    fast = speed > MOVING_RAD_S
    near = fast.copy()
    near[1:] |= fast[:-1]
    near[:-1] |= fast[1:]
    identical = np.all(steps == 0, axis=1)
    speed_jumps = np.abs(np.diff(steps * rate_hz, axis=0))  # (T-2,5)
    return MotionShape(
        moving_pairs=int(near.sum()),
        identical_fraction=float(identical[near].mean()) if near.any() else 0.0,
        step_over_limit=float((np.abs(steps) * rate_hz / velocity).max()),
        speed_jump_over_limit=float((speed_jumps * rate_hz / acceleration).max()) if len(speed_jumps) else 0.0,
    )


def arm_like(shape: MotionShape) -> bool:
    """The issue's criteria: under 2 % identical samples in motion, no step past the speed limit,
    no jump in speed past the acceleration limit (a float's slack of 1e-6)."""
    return (
        shape.identical_fraction < 0.02
        and shape.step_over_limit <= 1 + 1e-6
        and shape.speed_jump_over_limit <= 1 + 1e-6
    )
