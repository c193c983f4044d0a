"""A synthetic demonstrator: stands in for a human guiding Pepper's compliant arm.

It produces what the thesis collected by hand: for each placement of the cube, the final grasp
posture J_T (taught once, with one grasp style), observations of the mark from several head
orientations, and several kinesthetic demonstrations from varied rest postures to J_T.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from server.robot import workbench as wb
from server.robot.camera import CameraModel, project
from server.robot.kinematics import (
    ARMS,
    Arm,
    arm_limits,
    head_limits,
    rest_posture,
    solve_grasp_ik,
)
from server.robot.robot_model import URDF_MODEL, RobotModel
from server.robot.vision import detect_mark

if TYPE_CHECKING:  # the scene (pybullet) is imported where demos are made, not where poses are drawn
    from server.sim.scene import Scene

DEMO_RATE_HZ = 50.0
BENCH_CLEARANCE_M = 0.01  # every arm link stays this far above the bench along every demo
SENSOR_NOISE_RAD = 0.0015  # joint encoder noise, about 0.1°
# Grasp styles are held within this of the wanted approach; wider spans of the bench need the
# hand to turn a little, as a human's does.
APPROACH_TOL = 0.6


@dataclass(frozen=True)
class Observation:
    cx: float
    cy: float
    head_pitch: float
    head_yaw: float
    image: np.ndarray  # (H,W,3) uint8 mouth-camera image the centroid was detected in


@dataclass(frozen=True)
class TargetRecord:
    arm: Arm
    placement: int
    cube_xy: np.ndarray  # (2,)
    joints: np.ndarray  # (5,) J_T
    observations: list[Observation]


def solve_grasp_postures(arm: Arm, placements: list[int], robot: RobotModel = URDF_MODEL) -> dict[int, np.ndarray]:
    """J_T ``(5,)`` for each placement index the arm reaches, with one grasp style and continuous
    postures, as ``robot``'s encoders report them when its hand is on the mark (the teacher sees the
    real hand). A placement this robot cannot reach in that style is left out, as a teacher would.

    The first posture is the best of several restarts at the reachable placement nearest the
    middle of the arm's block; each further one is seeded from an already solved neighbour (breadth first), so
    the postures vary smoothly across the bench instead of jumping between IK branches.
    """
    approach, hand_up = wb.grasp_style(arm)
    xy = wb.PLACEMENTS[placements]
    lower, upper = arm_limits(arm)
    seeds = np.random.default_rng(0).uniform(lower, upper, (40, 5))
    reached = []
    for start in np.array(placements)[np.argsort(np.linalg.norm(xy - xy.mean(axis=0), axis=1))].tolist():
        goal = wb.mark_centre(wb.PLACEMENTS[start])
        candidates = [
            solve_grasp_ik(arm, goal, approach, hand_up, s, approach_tol=APPROACH_TOL, robot=robot) for s in seeds
        ]
        reached = [c for c in candidates if c.success]
        if reached:
            break
    if not reached:
        raise RuntimeError(f"the {arm} arm reaches none of placements {placements}")
    solved = {start: min(reached, key=lambda c: c.approach_error).q}
    tried = {start}
    queue = deque([start])
    while queue:
        here = queue.popleft()
        for p in placements:
            if p not in tried and np.linalg.norm(wb.PLACEMENTS[p] - wb.PLACEMENTS[here]) < wb.GRID_SPACING * 1.01:
                tried.add(p)
                goal = wb.mark_centre(wb.PLACEMENTS[p])
                result = solve_grasp_ik(
                    arm, goal, approach, hand_up, solved[here], approach_tol=APPROACH_TOL, robot=robot
                )
                if result.success:
                    solved[p] = result.q
                    queue.append(p)
    return solved


def sample_head_angles(
    rng: np.random.Generator, cube_xy: np.ndarray, model: CameraModel, robot: RobotModel = URDF_MODEL
) -> tuple[float, float]:
    """Head pitch and yaw at which the whole mark is inside ``robot``'s image, with a margin."""
    lower, upper = head_limits()
    aim_yaw = float(np.arctan2(cube_xy[1], cube_xy[0] + 0.038))
    corners = np.array([[cube_xy[0] + a, cube_xy[1] + b, wb.CUBE_TOP_Z] for a in (-0.01, 0.01) for b in (-0.01, 0.01)])
    for _ in range(1000):
        pitch = float(rng.uniform(-0.1, 0.45))
        yaw = float(np.clip(aim_yaw + rng.uniform(-0.35, 0.35), lower[1], upper[1]))
        uv, depth = project(model, corners, pitch, yaw, robot)
        if np.all(depth > 0) and np.all((uv > 0.05) & (uv < 0.95)):
            return pitch, yaw
    raise RuntimeError(f"no head orientation shows the mark at {cube_xy}")


def observe(
    scene: Scene, rng: np.random.Generator, cube_xy: np.ndarray, count: int, model: CameraModel
) -> list[Observation]:
    """``count`` observations of the cube at ``cube_xy`` from random head orientations."""
    scene.place_cube(cube_xy)
    observations: list[Observation] = []
    while len(observations) < count:
        pitch, yaw = sample_head_angles(rng, cube_xy, model, scene.truth)
        image = scene.render_camera(pitch, yaw, model)
        found = detect_mark(image)
        if found.cx is not None and found.cy is not None:
            observations.append(Observation(found.cx, found.cy, pitch, yaw, image))
    return observations


def varied_rest(rng: np.random.Generator, arm: Arm) -> np.ndarray:
    """A rest posture ``(5,)`` as a human leaves the arm: the nominal one ± 0.15 rad per joint."""
    lower, upper = arm_limits(arm)
    return np.clip(rest_posture(arm) + rng.uniform(-0.15, 0.15, 5), lower, upper)


def kinesthetic_demo(
    rng: np.random.Generator,
    arm: Arm,
    start: np.ndarray,
    target: np.ndarray,
    scene: Scene,
    rate_hz: float = DEMO_RATE_HZ,
) -> np.ndarray:
    """A demonstration from ``start`` to ``target`` ``(T,5)``, as a careful teacher guides it: a
    path on which any arm link comes nearer the bench than ``BENCH_CLEARANCE_M`` (every sample
    posed in the pybullet ``scene``) is redrawn."""
    for _ in range(200):
        demo = _guided_motion(rng, arm, start, target, rate_hz)
        if scene.bench_clearance(arm, demo) >= BENCH_CLEARANCE_M:
            return demo
    raise RuntimeError(f"no demonstration path from {start} to {target} clears the bench by {BENCH_CLEARANCE_M} m")


def _guided_motion(
    rng: np.random.Generator, arm: Arm, start: np.ndarray, target: np.ndarray, rate_hz: float
) -> np.ndarray:
    """A human-looking guided motion ``(T,5)`` from ``start`` to ``target``, sampled at ``rate_hz``.

    2-4 s of motion with a bell-shaped speed profile (minimum-jerk progress, skewed per demo),
    short holds before and after, an arc that lifts the hand (shoulder raised, elbow bent) before
    it comes down onto the cube, demo-to-demo variation in timing and path, and encoder noise.
    """
    from scipy.interpolate import (
        CubicSpline,  # scipy.interpolate: only where a demonstration is planned (not in an API process)
    )

    duration = rng.uniform(2.0, 4.0)
    hold_before, hold_after = rng.uniform(0.1, 0.35, 2)
    t = np.arange(0.0, hold_before + duration + hold_after + 1e-9, 1.0 / rate_hz)
    tau = np.clip((t - hold_before) / duration, 0.0, 1.0)
    tau = tau ** rng.uniform(0.8, 1.25)  # where the speed peaks: humans are rarely symmetric
    progress = 10 * tau**3 - 15 * tau**4 + 6 * tau**5  # (T,) minimum-jerk: bell-shaped speed
    # A teacher lifts the arm out sideways (shoulder rolled out, elbow opened) so that the hand
    # clears the bench's edge, sweeps it in above the bench, and sets it down onto the cube.
    sign = 1.0 if arm == "left" else -1.0
    lower, upper = arm_limits(arm)
    out = start.copy()
    out[0] -= rng.uniform(0.0, 0.2)
    out[1] = sign * rng.uniform(1.3, 1.45)
    out[3] = -sign * rng.uniform(0.2, 0.4)
    above = target + np.array(
        [-rng.uniform(0.2, 0.35), sign * rng.uniform(0.3, 0.45), 0.0, sign * rng.uniform(0.1, 0.25), 0.0]
    )
    knots = [0.0, rng.uniform(0.3, 0.38), rng.uniform(0.62, 0.7), 1.0]
    postures = np.clip(np.stack([start, out, above, target]), lower, upper)
    path = CubicSpline(knots, postures, bc_type="clamped")(progress)
    noisy = path + rng.normal(0.0, SENSOR_NOISE_RAD, path.shape)
    return np.clip(noisy, lower, upper)


@dataclass(frozen=True)
class ExampleData:
    demos: list[tuple[Arm, int, np.ndarray]]  # (arm, placement, samples (T,5)) at DEMO_RATE_HZ
    targets: list[TargetRecord]


def generate_example_data(
    seed: int = 0,
    demos_per_grasp: int = 4,
    observations_per_target: int = 5,
    model: CameraModel | None = None,
    robot: RobotModel = URDF_MODEL,
) -> ExampleData:
    """The example data set: every placement's J_T, observations and demonstrations, taught on
    the simulated robot whose truth is ``robot``."""
    model = model or CameraModel()
    rng = np.random.default_rng(seed)
    demos: list[tuple[Arm, int, np.ndarray]] = []
    targets: list[TargetRecord] = []
    from server.sim.scene import Scene

    with Scene(robot) as scene:
        for arm in ARMS:
            mine = wb.side_placements(arm)
            postures = solve_grasp_postures(arm, mine, robot)
            for p in postures:
                cube_xy = wb.PLACEMENTS[p]
                observations = observe(scene, rng, cube_xy, observations_per_target, model)
                targets.append(TargetRecord(arm, p, cube_xy, postures[p], observations))
                for _ in range(demos_per_grasp):
                    demo = kinesthetic_demo(rng, arm, varied_rest(rng, arm), postures[p], scene)
                    demos.append((arm, p, demo))
    return ExampleData(demos, targets)


def projected_targets(
    robot: RobotModel,
    rng: np.random.Generator,
    views: int = 5,
    pixel_noise: float = 0.2,
    model: CameraModel | None = None,
) -> dict[Arm, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Target records as the teacher makes them on ``robot``, without rendering: per arm, J_T
    ``(K,5)`` of every placement it reaches, ``views`` observations each ``(M,4)`` (Cx, Cy, Hp, Hy:
    the mark's centre projected through ``robot``'s camera plus ``pixel_noise`` px of detection
    noise) and their owners ``(M,)``. For calibration studies, where images add only time."""
    model = model or CameraModel()
    out: dict[Arm, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
    for arm in ARMS:
        postures = solve_grasp_postures(arm, wb.side_placements(arm), robot)
        joints, rows, owner = [], [], []
        for k, (placement, posture) in enumerate(sorted(postures.items())):
            xy = wb.PLACEMENTS[placement]
            joints.append(posture)
            for _ in range(views):
                pitch, yaw = sample_head_angles(rng, xy, model, robot)
                uv, _ = project(model, wb.mark_centre(xy)[None], pitch, yaw, robot)
                noise = rng.normal(0.0, pixel_noise, 2) / np.array([model.width, model.height])
                rows.append([*(uv[0] + noise), pitch, yaw])
                owner.append(k)
        out[arm] = (np.array(joints), np.array(rows), np.array(owner))
    return out
