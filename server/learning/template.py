"""Demonstrations of one grasp → a fixed-length template trajectory (thesis §3.1, §4.2).

Demos are trimmed to their motion and resampled to 25 steps, then averaged per step. Optionally
they are first aligned in time to a reference demo by dynamic time warping (Lin et al.'s
synchronisation): linear resampling averages a fast-then-slow demo with a slow-then-fast one into a
blur, DTW matches like with like before averaging. DTW comes from ``dtaidistance`` (C
implementation, maintained, multivariate ``dtw_ndim``, no heavy dependencies).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from dtaidistance import dtw_ndim

TemplateMethod = Literal["mean", "dtw"]
TEMPLATE_METHODS: tuple[TemplateMethod, ...] = ("mean", "dtw")

TEMPLATE_STEPS = 25  # thesis: the generator emits 25 steps of 5 joints


SPEED_WINDOW_S = 0.2  # joint speed is measured over this long, to ride over encoder noise


def motion_span(samples: np.ndarray, rate_hz: float, speed_threshold: float = 0.05) -> tuple[int, int]:
    """First and last sample index ``(i, j)`` of the motion in ``samples`` ``(T,5)``.

    The holds before and after a guided motion are not part of it: the span runs from the first
    to the last sample whose joint speed (rad/s, over a 0.2 s window: a window in samples would
    see encoder noise as motion at high rates and trim differently at every rate) exceeds
    ``speed_threshold``.
    """
    window = max(1, min(len(samples) - 1, round(SPEED_WINDOW_S * rate_hz)))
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


def resample_in_time(samples: np.ndarray, rate_hz: float, new_rate_hz: float) -> np.ndarray:
    """``(T,5)`` sampled at ``rate_hz`` → the same motion at ``new_rate_hz`` (linear), same span."""
    duration = (len(samples) - 1) / rate_hz
    return resample(samples, max(2, round(duration * new_rate_hz) + 1))


def average_template(
    demos: list[np.ndarray],
    rates_hz: float | Sequence[float],
    steps: int = TEMPLATE_STEPS,
    method: TemplateMethod = "mean",
) -> Template:
    """Trim each demo ``(T_i,5)`` to its motion, (optionally DTW-align,) resample to ``steps``, average.

    ``rates_hz`` is every demo's sampling rate (one number when they share it): each demo is
    trimmed by its own rate, and the template's duration is the mean of the motions' durations in
    seconds, so demos recorded at 25, 30 and 50 Hz make one template. The DTW reference is the demo
    of median motion duration (so that warping stretches and squeezes about equally); the others
    are brought to its rate before they are warped onto it.
    """
    if not demos:
        raise ValueError("a template needs at least one demonstration")
    if method not in TEMPLATE_METHODS:
        raise ValueError(f"unknown template method {method!r}: use one of {TEMPLATE_METHODS}")
    rates = [float(rates_hz)] * len(demos) if isinstance(rates_hz, int | float) else [float(r) for r in rates_hz]
    if len(rates) != len(demos):
        raise ValueError(f"{len(demos)} demos but {len(rates)} rates")
    motions = []
    for demo, rate in zip(demos, rates, strict=True):
        first, last = motion_span(demo, rate)
        motions.append(demo[first : last + 1])
    durations = [(len(m) - 1) / rate for m, rate in zip(motions, rates, strict=True)]
    duration = float(np.mean(durations))
    if method == "dtw":
        median = int(np.argsort(durations)[len(durations) // 2])
        reference = motions[median]
        motions = [
            dtw_align(reference, resample_in_time(m, r, rates[median])) for m, r in zip(motions, rates, strict=True)
        ]
    stack = np.stack([resample(m, steps) for m in motions])
    return Template(stack.mean(axis=0), stack.std(axis=0), len(demos), duration, method)
