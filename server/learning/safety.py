"""The execution safety filter: nothing reaches a robot outside its joint limits or too fast.

A generated trajectory is a list of waypoints; it is played over a duration. Values slightly
outside a limit (network error) are clipped and reported; values far outside, or not finite, are
refused. A duration that would need more than the motors' speed limit is stretched, and reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cache

import numpy as np

from server.robot.kinematics import Arm, arm_chain, arm_joint_names, arm_limits

CLIP_TOLERANCE = 0.1  # rad: beyond this outside a limit the trajectory is refused, not clipped
SPEED_FRACTION = 0.5  # of the motors' velocity limit, for a robot moving near people


@dataclass
class SafetyReport:
    accepted: bool
    duration_s: float  # the duration to play it over (stretched if the requested one was too fast)
    clipped: dict[str, float] = field(default_factory=dict)  # joint → largest excess clipped (rad)
    stretched_from_s: float | None = None
    reasons: list[str] = field(default_factory=list)  # why it was refused

    def as_dict(self) -> dict:
        return {
            "accepted": self.accepted,
            "duration_s": self.duration_s,
            "clipped": self.clipped,
            "stretched_from_s": self.stretched_from_s,
            "reasons": self.reasons,
        }


@cache
def speed_limits(arm: Arm) -> np.ndarray:
    """``(5,)`` rad/s: the fraction of the motors' velocity limits a motion may use (read-only)."""
    limits = np.array([j.velocity for j in arm_chain(arm).revolute]) * SPEED_FRACTION
    limits.flags.writeable = False
    return limits


def check_trajectory(arm: Arm, waypoints: np.ndarray, duration_s: float) -> tuple[np.ndarray, SafetyReport]:
    """Filter ``waypoints`` ``(S,5)`` to be played evenly over ``duration_s``.

    Returns the (possibly clipped) waypoints and a report; play them only if ``accepted``.
    """
    waypoints = np.asarray(waypoints, float)
    names = arm_joint_names(arm)
    if waypoints.ndim != 2 or waypoints.shape[1] != 5 or len(waypoints) < 2:
        return waypoints, SafetyReport(False, duration_s, reasons=[f"expected (steps≥2, 5), got {waypoints.shape}"])
    if not np.isfinite(waypoints).all():
        return waypoints, SafetyReport(False, duration_s, reasons=["trajectory has non-finite values"])
    lower, upper = arm_limits(arm)
    excess = np.maximum(lower - waypoints, waypoints - upper).max(axis=0)  # (5,)
    reasons = [
        f"{names[j]} goes {excess[j]:.3f} rad past its limit (more than {CLIP_TOLERANCE} rad)"
        for j in np.flatnonzero(excess > CLIP_TOLERANCE)
    ]
    if reasons:
        return waypoints, SafetyReport(False, duration_s, reasons=reasons)
    clipped = {names[j]: float(excess[j]) for j in np.flatnonzero(excess > 0)}
    safe = np.minimum(np.maximum(waypoints, lower), upper)
    needed = (np.abs(safe[1:] - safe[:-1]) / speed_limits(arm)).max() * (len(safe) - 1)
    if needed > duration_s:
        return safe, SafetyReport(True, float(needed), clipped, stretched_from_s=duration_s)
    return safe, SafetyReport(True, duration_s, clipped)


def timed(waypoints: np.ndarray, duration_s: float, rate_hz: float) -> np.ndarray:
    """Waypoints ``(S,5)`` spread evenly over ``duration_s`` → samples ``(T,5)`` at ``rate_hz``."""
    source = np.linspace(0.0, duration_s, len(waypoints))
    times = np.arange(0.0, duration_s + 1e-9, 1.0 / rate_hz)
    return np.stack([np.interp(times, source, waypoints[:, j]) for j in range(waypoints.shape[1])], axis=1)
