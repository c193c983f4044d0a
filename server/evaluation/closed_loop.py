"""The closed loop on the simulated robot: place the cube, see the mark, choose the arm, plan,
filter and execute, and count what was grasped."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING

import numpy as np

from server.learning.hand_selector import HandSelector
from server.learning.policy import ArmPolicy
from server.learning.safety import check_trajectory, timed
from server.robot import workbench as wb
from server.robot.camera import CameraModel
from server.robot.kinematics import ARMS, Arm
from server.robot.robot_model import URDF_MODEL, RobotModel
from server.robot.vision import detect_mark

if TYPE_CHECKING:  # the simulator (pybullet) is imported where a loop runs, not where results are read
    from server.sim.scene import Scene

SUCCESS_DISTANCE_M = 0.02  # a grasp is reached when the grasp point ends within 2 cm of the mark
EXECUTION_RATE_HZ = 50.0


@dataclass
class GraspTrial:
    cube_xy: list[float]
    on_grid: bool
    expected_arm: str  # the arm whose side of the bench the cube is on
    chosen_arm: str | None
    detected: bool
    distance_mm: float | None
    hit_bench: bool
    success: bool
    note: str = ""
    waypoints: list[list[float]] | None = None  # (S,5) what was executed, after the safety filter
    duration_s: float | None = None


def grasp_once(
    scene: Scene,
    camera: CameraModel,
    selector: HandSelector,
    policies: dict[str, ArmPolicy],
    cube_xy: np.ndarray,
    on_grid: bool,
    rng: np.random.Generator,
) -> GraspTrial:
    """One closed-loop attempt: place → render → detect → choose arm → generate → filter → execute."""
    cube_xy = np.asarray(cube_xy, float)
    expected = wb.arm_for_side(cube_xy[1])
    trial = GraspTrial(cube_xy.tolist(), on_grid, expected, None, False, None, False, False)
    from server.sim.demonstrator import sample_head_angles, varied_rest

    scene.place_cube(cube_xy)
    scene.rest_arms()
    pitch, yaw = sample_head_angles(rng, cube_xy, camera, scene.truth)
    found = detect_mark(scene.render_camera(pitch, yaw, camera))
    if not found.found:
        trial.note = f"mark not detected: {found.reason}"
        return trial
    trial.detected = True
    observation = np.array([[found.cx, found.cy, pitch, yaw]])
    arm: Arm = ARMS[int(selector.predict(observation)[0])]
    trial.chosen_arm = arm
    if arm not in policies:
        trial.note = f"no generator for the {arm} arm"
        return trial
    policy = policies[arm]
    waypoints = policy.plan(observation, varied_rest(rng, arm)[None], camera)[0]
    safe, report = check_trajectory(arm, waypoints, policy.duration_s)
    if not report.accepted:
        trial.note = "refused by the safety filter: " + "; ".join(report.reasons)
        return trial
    trial.waypoints, trial.duration_s = safe.tolist(), report.duration_s
    result = scene.execute(arm, timed(safe, report.duration_s, EXECUTION_RATE_HZ), EXECUTION_RATE_HZ)
    trial.distance_mm = result.distance_to_target * 1000.0
    trial.hit_bench = result.hit_bench
    trial.success = result.distance_to_target <= SUCCESS_DISTANCE_M and not result.hit_bench
    return trial


def off_grid_placements(count: int, rng: np.random.Generator, min_gap: float = 0.01) -> np.ndarray:
    """``(count,2)`` cube positions inside the grid's hull, at least ``min_gap`` from every grid point."""
    xs, ys = wb.PLACEMENTS[:, 0], wb.PLACEMENTS[:, 1]
    out: list[np.ndarray] = []
    while len(out) < count:
        xy = np.array([rng.uniform(xs.min(), xs.max()), rng.uniform(ys.min(), ys.max())])
        if np.linalg.norm(wb.PLACEMENTS - xy, axis=1).min() >= min_gap:
            out.append(xy)
    return np.array(out)


def rate_table(trials: list[GraspTrial]) -> dict:
    """Success counts and rates per expected arm and overall, on and off the grid."""
    table: dict = {}
    for where, on in (("on_grid", True), ("off_grid", False)):
        group = [t for t in trials if t.on_grid == on]
        row = {}
        for arm in (*ARMS, "overall"):
            mine = [t for t in group if arm in ("overall", t.expected_arm)]
            hits = sum(t.success for t in mine)
            row[arm] = {"trials": len(mine), "successes": hits, "rate": hits / len(mine) if mine else None}
        # The hand selector's mistakes: the arm chosen is not the one on the cube's side of the bench.
        row["overall"]["wrong_arm"] = sum(t.chosen_arm not in (None, t.expected_arm) for t in group)
        table[where] = row
    return table


def trial_dicts(trials: list[GraspTrial]) -> list[dict]:
    return [asdict(t) for t in trials]


def closed_loop(
    selector: HandSelector,
    policies: dict[str, ArmPolicy],
    camera: CameraModel,
    off_grid: int,
    seed: int = 0,
    on_each: Callable[[int, int], None] | None = None,
    truth: RobotModel = URDF_MODEL,
) -> list[GraspTrial]:
    """Every grid placement once, then ``off_grid`` random placements inside the grid's hull, on
    the simulated robot whose truth is ``truth`` (the policies plan with their own model of it)."""
    rng = np.random.default_rng(seed)
    placements = [(xy, True) for xy in wb.PLACEMENTS] + [(xy, False) for xy in off_grid_placements(off_grid, rng)]
    trials = []
    from server.sim.scene import Scene

    with Scene(truth) as scene:
        for i, (xy, on_grid) in enumerate(placements):
            trials.append(grasp_once(scene, camera, selector, policies, xy, on_grid, rng))
            if on_each is not None:
                on_each(i + 1, len(placements))
    return trials
