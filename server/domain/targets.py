"""Target records: how far each camera sighting of a target is from where its other sightings put
the mark, so a photo taken after the cube moved is flagged rather than kept silently."""

from __future__ import annotations

import numpy as np

from server.robot import workbench as wb
from server.robot.camera import CameraModel, pixel_to_plane
from storage.models import Observation

INCONSISTENT_MM = 20.0  # well past detection noise (a few mm), well under the gap between placements (5 cm)


def sighting_offsets_mm(observations: list[Observation]) -> list[float | None]:
    """For each sighting, the distance (mm) on the cube's top plane between the point its pixel and
    head angles see and the median of the point the others see; None where there are no others to
    compare with or a ray misses the bench. The mouth camera's model is the URDF's."""
    if len(observations) < 2:
        return [None] * len(observations)
    rows = np.array([[o.cx, o.cy, o.head_pitch, o.head_yaw] for o in observations], float)
    points, valid = pixel_to_plane(CameraModel(), rows[:, :2], rows[:, 2], rows[:, 3], wb.CUBE_TOP_Z)
    offsets: list[float | None] = []
    for i in range(len(observations)):
        others = valid.copy()
        others[i] = False
        if not valid[i] or not others.any():
            offsets.append(None)
            continue
        centre = np.median(points[others, :2], axis=0)
        offsets.append(round(float(1000 * np.linalg.norm(points[i, :2] - centre)), 1))
    return offsets


def sighting_warning(offset_mm: float | None) -> str | None:
    if offset_mm is None or offset_mm <= INCONSISTENT_MM:
        return None
    return (
        f"this sighting puts the mark {offset_mm:.0f} mm from where the target's other sightings put it: "
        "was the cube moved, or is it another target's photo?"
    )
