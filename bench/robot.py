"""Robot benchmarks: batch FK throughput (ours vs yourdfpy) and render + detect time."""

from __future__ import annotations

import time

import numpy as np
import yourdfpy

from server.robot import workbench as wb
from server.robot.camera import CameraModel
from server.robot.kinematics import URDF_PATH, arm_fk, arm_joint_names, arm_limits, grasp_frame
from server.robot.vision import detect_mark
from server.sim.demonstrator import sample_head_angles
from server.sim.scene import Scene


def best_of(fn, repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def fk_throughput() -> list[tuple[str, str]]:
    lower, upper = arm_limits("left")
    rng = np.random.default_rng(0)
    batch = rng.uniform(lower, upper, (1_000_000, 5))
    ours = len(batch) / best_of(lambda: arm_fk("left", batch))
    urdf = yourdfpy.URDF.load(str(URDF_PATH))
    names = arm_joint_names("left")
    few = batch[:2000]

    def reference() -> None:
        for q in few:
            urdf.update_cfg(dict(zip(names, q, strict=True)))
            urdf.get_transform(grasp_frame("left"), "torso")

    theirs = len(few) / best_of(reference, repeats=1)
    return [
        ("FK, ours (numpy batch of 1 M)", f"{ours / 1e6:.2f} M configs/s"),
        ("FK, yourdfpy (one at a time)", f"{theirs / 1e3:.2f} k configs/s"),
        ("FK speed-up", f"{ours / theirs:,.0f}x"),
    ]


def render_and_detect() -> list[tuple[str, str]]:
    rows = []
    with Scene() as scene:
        for width, height in ((320, 240), (640, 480)):
            model = CameraModel(width, height)
            rng = np.random.default_rng(1)
            render_s, detect_s = [], []
            for placement in range(0, 24, 2):
                xy = wb.PLACEMENTS[placement]
                scene.place_cube(xy)
                pitch, yaw = sample_head_angles(rng, xy, model)
                start = time.perf_counter()
                image = scene.render_camera(pitch, yaw, model)
                render_s.append(time.perf_counter() - start)
                start = time.perf_counter()
                detect_mark(image)
                detect_s.append(time.perf_counter() - start)
            rows.append((f"render {width}x{height} (TinyRenderer)", f"{1000 * np.median(render_s):.1f} ms"))
            rows.append((f"detect {width}x{height}", f"{1000 * np.median(detect_s):.2f} ms"))
    return rows
