"""Demonstrations of one grasp → a fixed-length template trajectory (thesis §3.1, §4.2).

Demos are trimmed to their motion and resampled to 25 steps, then averaged per step. Optionally
they are first aligned in time to a reference demo by dynamic time warping (Lin et al.'s
synchronisation): linear resampling averages a fast-then-slow demo with a slow-then-fast one into a
blur, DTW matches like with like before averaging. DTW comes from ``dtaidistance`` (C
implementation, maintained, multivariate ``dtw_ndim``, no heavy dependencies).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from dtaidistance import dtw_ndim

TemplateMethod = Literal["mean", "dtw"]
TEMPLATE_METHODS: tuple[TemplateMethod, ...] = ("mean", "dtw")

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


def dtw_align(reference: np.ndarray, demo: np.ndarray) -> np.ndarray:
    """``demo`` ``(T,5)`` warped onto the time axis of ``reference`` ``(R,5)`` → ``(R,5)``.

    Each reference sample gets the mean of the demo samples the warping path matches to it.
    """
    path = np.asarray(dtw_ndim.warping_path(reference.astype(np.double), demo.astype(np.double), use_c=True))
    sums = np.zeros_like(reference, dtype=float)
    np.add.at(sums, path[:, 0], demo[path[:, 1]])
    counts = np.bincount(path[:, 0], minlength=len(reference))
    return sums / counts[:, None]


@dataclass(frozen=True)
class Template:
    mean: np.ndarray  # (steps,5) the averaged trajectory
    spread: np.ndarray  # (steps,5) per-step standard deviation across the demos
    demo_count: int
    duration_s: float  # mean duration of the demos' motion: how long to play the template for
    method: TemplateMethod = "mean"


def average_template(
    demos: list[np.ndarray], rate_hz: float, steps: int = TEMPLATE_STEPS, method: TemplateMethod = "mean"
) -> Template:
    """Trim each demo ``(T_i,5)`` to its motion, (optionally DTW-align,) resample to ``steps``, average.

    The DTW reference is the demo of median motion length, so that warping stretches and
    squeezes about equally.
    """
    if not demos:
        raise ValueError("a template needs at least one demonstration")
    if method not in TEMPLATE_METHODS:
        raise ValueError(f"unknown template method {method!r}: use one of {TEMPLATE_METHODS}")
    motions = []
    for demo in demos:
        first, last = motion_span(demo, rate_hz)
        motions.append(demo[first : last + 1])
    duration = float(np.mean([len(m) - 1 for m in motions]) / rate_hz)
    if method == "dtw":
        lengths = [len(m) for m in motions]
        reference = motions[int(np.argsort(lengths)[len(lengths) // 2])]
        motions = [dtw_align(reference, m) for m in motions]
    stack = np.stack([resample(m, steps) for m in motions])
    return Template(stack.mean(axis=0), stack.std(axis=0), len(demos), duration, method)
