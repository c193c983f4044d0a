"""What the 3D view shows, as the API and the bridge describe it (no viser here: an API process
names these without running a view)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from server.robot.kinematics import Arm

PALETTE = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75)]
RECORD_RATE_HZ = 50.0  # the thesis's rate; the simulated arm moves on the same clock
API_OWNER = "the API"


def api_owner(name: str) -> str:
    """Whose a recording started over the API is: the user's (another user's Stop is refused)."""
    return f"{API_OWNER} ({name})"


@dataclass
class Track:
    arm: Arm
    samples: np.ndarray  # (T,5)
    label: str
    colour: tuple[int, int, int] = PALETTE[0]


@dataclass
class Shown:
    title: str
    rate_hz: float
    tracks: list[Track]
    taught: dict[str, np.ndarray] = field(default_factory=dict)  # arm → J_T (5,) shown as a ghost

    def summary(self) -> dict:
        return {
            "title": self.title,
            "rate_hz": self.rate_hz,
            "tracks": [{"arm": t.arm, "label": t.label, "samples": len(t.samples)} for t in self.tracks],
        }
