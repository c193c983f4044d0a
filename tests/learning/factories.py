"""Small learning-stage objects for tests, built from the bundled example data."""

from __future__ import annotations

from functools import cache

import numpy as np

from server.core.records import load_data_dir
from server.learning.dataset import ArmData, arm_data
from server.learning.specs import GeneratorJob, GeneratorMeta, TemplateMeta
from server.learning.training import TrainConfig
from server.sim.example_data import BUNDLED_EXAMPLE_DIR


@cache
def example_arm(arm: str) -> ArmData:
    return arm_data(load_data_dir(BUNDLED_EXAMPLE_DIR), arm)


def tiny_regression(rows: int = 64, steps: int = 6, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Inputs ``(rows,9)`` and smooth trajectories ``(rows,steps,5)`` that depend on them."""
    rng = np.random.default_rng(seed)
    inputs = rng.uniform(-1, 1, (rows, 9)).astype(np.float32)
    ramp = np.linspace(0, 1, steps)[None, :, None]
    trajectories = inputs[:, None, 4:] * (1 - ramp) + inputs[:, None, :5] * ramp
    return inputs, trajectories.astype(np.float32)


def generator_meta(arm: str = "left", kind: str = "gru") -> GeneratorMeta:
    return GeneratorMeta(
        arm=arm,
        job=GeneratorJob(kind),
        method={},
        train=TrainConfig(),
        inputs=[],
        template=TemplateMeta(mean=[[0.0] * 5], spread=[[0.0] * 5], demo_count=1, duration_s=1.0, method="mean"),
        held_out=[],
        held_out_joints=[],
        grasp_offset=[0.0, 0.0, 0.0],
        synthesised_targets=0,
        training_rows=0,
        history=[],
    )
