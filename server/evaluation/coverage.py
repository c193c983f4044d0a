"""Where on the bench a generator is good, and where teaching one more grasp would help most.

The map is measured as a user would on the real bench, with the simulation as ground truth: a cube
at each reachable placement, seen through the camera model from head angles that keep the mark in
view, the generator run from a varied rest posture, its final posture's grasp point (FK) scored
against the mark's centre.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.learning.dataset import ArmData, TaughtStyle
from server.learning.policy import ArmPolicy
from server.robot import workbench as wb
from server.robot.camera import project
from server.robot.kinematics import Arm, arm_fk
from server.sim.demonstrator import sample_head_angles, varied_rest

MAP_SPACING_M = 0.02
MAP_MARGIN_M = 0.04  # how far past the taught placements the map reaches
MAP_VIEWS = 3  # observations (head angles and starts) per placement
SUGGESTION_GAP_M = 0.03  # a suggestion keeps this far from taught placements and other suggestions
GAP_SLACK_M = 1e-9  # grid points exactly a gap apart must not depend on the last bit of a norm


@dataclass
class BenchMap:
    """Grasp-point error over the reachable bench for one arm's generator."""

    arm: Arm
    xy: np.ndarray  # (P,2) placements the arm can grasp in the taught style
    error_mm: np.ndarray  # (P,) median over the views: generated grasp point vs the mark
    spread_mm: np.ndarray  # (P,) RMS spread of the generated grasp points over the views
    taught_xy: np.ndarray  # (K,2) the taught placements the generator trained on

    def as_dict(self) -> dict:
        return {
            "arm": self.arm,
            "xy": self.xy.round(4).tolist(),
            "error_mm": self.error_mm.round(2).tolist(),
            "spread_mm": self.spread_mm.round(2).tolist(),
            "taught_xy": self.taught_xy.round(4).tolist(),
        }

    @classmethod
    def from_dict(cls, raw: dict) -> BenchMap:
        return cls(
            raw["arm"],
            np.asarray(raw["xy"], float).reshape(-1, 2),
            np.asarray(raw["error_mm"], float),
            np.asarray(raw["spread_mm"], float),
            np.asarray(raw["taught_xy"], float).reshape(-1, 2),
        )


def reachable_placements(style: TaughtStyle, spacing_m: float = MAP_SPACING_M, margin_m: float = MAP_MARGIN_M):
    """``(P,2)`` cube positions on a ``spacing_m`` grid around the taught ones (on the bench, on the
    arm's side of it) that the arm can grasp in the taught style."""
    taught = style.marks[:, :2]
    lo = np.maximum(taught.min(axis=0) - margin_m, [wb.BENCH_X_RANGE[0] + wb.CUBE_SIZE, wb.BENCH_Y_RANGE[0]])
    hi = np.minimum(taught.max(axis=0) + margin_m, [wb.BENCH_X_RANGE[1], wb.BENCH_Y_RANGE[1]])
    lo = np.ceil(lo / spacing_m - 1e-9) * spacing_m  # on round coordinates, the same for every model
    grid = np.stack(np.meshgrid(*(np.arange(lo[i], hi[i] + 1e-9, spacing_m) for i in range(2)), indexing="ij"), -1)
    grid = grid.reshape(-1, 2)
    grid = grid[wb.on_arm_side(grid, style.arm)]
    return np.array([xy for xy in grid if style.grasp(xy).success]).reshape(-1, 2)


def measure_bench_map(
    policy: ArmPolicy,
    data: ArmData,
    training: np.ndarray,
    rng: np.random.Generator,
    views: int = MAP_VIEWS,
    placements: np.ndarray | None = None,
) -> BenchMap:
    """The map for ``policy`` trained on ``data``'s ``training`` targets, simulated on the
    planner's model of the robot (``data.robot``); ``placements`` ``(P,2)`` defaults to every
    reachable one."""
    style = TaughtStyle.of(data, training)
    xy = reachable_placements(style) if placements is None else np.asarray(placements, float).reshape(-1, 2)
    repeated = np.repeat(xy, views, axis=0)
    marks = np.column_stack([repeated, np.full(len(repeated), wb.CUBE_TOP_Z)])
    heads = np.array([sample_head_angles(rng, p, data.camera, data.robot) for p in repeated]).reshape(-1, 2)
    uv, _ = project(data.camera, marks, heads[:, 0], heads[:, 1], data.robot)
    starts = np.stack([varied_rest(rng, data.arm) for _ in repeated]).reshape(-1, 5)
    final = policy.plan(np.column_stack([uv, heads]), starts, data.camera)[:, -1]
    reached = arm_fk(data.arm, final, data.robot)[0]
    reached = reached.reshape(len(xy), views, 3)
    errors = 1000.0 * np.linalg.norm(reached - marks.reshape(len(xy), views, 3), axis=2)
    spread = 1000.0 * np.sqrt(((reached - reached.mean(axis=1, keepdims=True)) ** 2).sum(axis=2).mean(axis=1))
    return BenchMap(data.arm, xy, np.median(errors, axis=1), spread, style.marks[:, :2])


def teach_next(
    bench_map: BenchMap, count: int = 1, gap_m: float = SUGGESTION_GAP_M, avoid_xy: np.ndarray | None = None
) -> list[dict]:
    """The ``count`` placements where one more taught grasp should help most: the largest errors on
    the map, each at least ``gap_m`` from every taught placement (the map's, and ``avoid_xy``
    ``(K,2)``: grasps taught that the model did not train on) and from the ones chosen before it
    (so that several suggestions spread over the weak areas instead of crowding one)."""
    chosen: list[dict] = []
    taken = [*bench_map.taught_xy, *(() if avoid_xy is None else avoid_xy)]
    for i in np.argsort(-bench_map.error_mm, kind="stable"):
        if len(chosen) == count:
            break
        xy = bench_map.xy[i]
        if taken and np.linalg.norm(np.asarray(taken) - xy, axis=1).min() < gap_m - GAP_SLACK_M:
            continue
        taken.append(xy)
        chosen.append(
            {
                "x": float(xy[0]),
                "y": float(xy[1]),
                "error_mm": float(bench_map.error_mm[i]),
                "spread_mm": float(bench_map.spread_mm[i]),
            }
        )
    return chosen
