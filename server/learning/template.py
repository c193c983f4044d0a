"""Demonstrations of one grasp → a fixed-length template trajectory (thesis §3.1, §4.2)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TEMPLATE_STEPS = 25  # thesis: the generator emits 25 steps of 5 joints


def motion_span(samples: np.ndarray, rate_hz: float, speed_threshold: float = 0.05) -> tuple[int, int]:
    """First and last sample index ``(i, j)`` of the motion in ``samples`` ``(T,5)``.

    The holds before and after a guided motion are not part of it: the span runs from the first
    to the last sample whose joint speed (rad/s, over a 5-sample window to ride over encoder
    noise) exceeds ``speed_threshold``.
    """
    window = 5
    speed = np.linalg.norm(samples[window:] - samples[:-window], axis=1) * rate_hz / window
    moving = np.flatnonzero(speed > speed_threshold)
    if len(moving) == 0:
        return 0, len(samples) - 1
    return int(moving[0]), int(min(moving[-1] + window, len(samples) - 1))


def resample(samples: np.ndarray, steps: int = TEMPLATE_STEPS) -> np.ndarray:
    """Linear resampling of ``(T,5)`` samples over normalised time to ``(steps,5)``."""
    source = np.linspace(0.0, 1.0, len(samples))
    target = np.linspace(0.0, 1.0, steps)
    return np.stack([np.interp(target, source, samples[:, j]) for j in range(samples.shape[1])], axis=1)


@dataclass(frozen=True)
class Template:
    mean: np.ndarray  # (steps,5) the averaged trajectory
    spread: np.ndarray  # (steps,5) per-step standard deviation across the demos
    demo_count: int


def average_template(demos: list[np.ndarray], rate_hz: float, steps: int = TEMPLATE_STEPS) -> Template:
    """Trim each demo ``(T_i,5)`` to its motion, resample to ``steps`` and average per step."""
    if not demos:
        raise ValueError("a template needs at least one demonstration")
    trimmed = []
    for demo in demos:
        first, last = motion_span(demo, rate_hz)
        trimmed.append(resample(demo[first : last + 1], steps))
    stack = np.stack(trimmed)
    return Template(stack.mean(axis=0), stack.std(axis=0), len(demos))
