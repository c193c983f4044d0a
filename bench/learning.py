"""Learning-pipeline benchmarks: building an augmented data set of the thesis's size."""

from __future__ import annotations

import time

import numpy as np

from server.example_data import BUNDLED_EXAMPLE_DIR
from server.formats import load_data_dir
from server.learning.template import average_template
from server.learning.transform import augment
from server.robot.kinematics import arm_limits

THESIS_ROWS_PER_ARM = 150_528  # 49 observations × 3,072 starts


def augmentation() -> list[tuple[str, str]]:
    data = load_data_dir(BUNDLED_EXAMPLE_DIR)
    rows = []
    for arm in ("left", "right"):
        demos = [d.samples for d in data.demos if d.arm == arm]
        targets = [t for t in data.targets if t.arm == arm]
        template = average_template(demos, 50.0).mean
        joints = np.stack([t.joints for t in targets])
        observations = np.array([[o.cx, o.cy, o.head_pitch, o.head_yaw] for t in targets for o in t.observations])
        owner = np.array([i for i, t in enumerate(targets) for _ in t.observations])
        per_observation = -(-THESIS_ROWS_PER_ARM // len(observations))
        lower, upper = arm_limits(arm)
        times = []
        for seed in range(5):
            start = time.perf_counter()
            built = augment(
                template, joints, observations, owner, per_observation, lower, upper, np.random.default_rng(seed)
            )
            times.append(time.perf_counter() - start)
        rows.append(
            (
                f"augment {arm}: {len(built.inputs):,} trajectory sets",
                f"{1000 * min(times):.0f} ms (best of 5), {1000 * np.median(times):.0f} ms median",
            )
        )
    return rows
