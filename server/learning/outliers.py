"""Which demonstrations look wrong: each demo measured against the others of its arm.

Four measures per demo — the DTW distance of its motion to the mean of its grasp's other demos,
its duration, its peak joint speed, how far its start posture is from the others' — each turned
into a robust z-score (distance from the median in units of the median absolute deviation). A
demo's suspicion is its largest score; the measures above ``FLAG_AT`` are named as reasons.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from dtaidistance import dtw_ndim

from server.learning.template import motion_span, resample

FLAG_AT = 3.5  # robust z-score from which a measure is named as a reason
MOTION_STEPS = 50


@dataclass(frozen=True)
class Suspicion:
    score: float  # the largest robust z-score of the demo's measures (0: typical)
    reasons: list[str]


def robust_z(values: np.ndarray) -> np.ndarray:
    """``(N,)`` how many median absolute deviations each value lies above the median (≥ 0)."""
    median = np.median(values)
    spread = np.median(np.abs(values - median)) * 1.4826  # a normal distribution's σ
    spread = max(spread, 1e-9, 0.05 * abs(median))  # identical demos must not make a tiny spread
    return np.maximum(values - median, 0.0) / spread


def suspicions(demos: list[np.ndarray], rates_hz: list[float], grasp: np.ndarray) -> list[Suspicion]:
    """One Suspicion per demo ``(T_i,5)`` at ``rates_hz``; ``grasp`` ``(N,)`` says which demos grasp
    the same target (their motions are compared with each other's mean)."""
    motions = []
    for samples, rate in zip(demos, rates_hz, strict=True):
        start, end = motion_span(samples, rate)
        motions.append(resample(samples[start : end + 1], MOTION_STEPS))
    motions_arr = np.stack(motions)
    dtw = np.zeros(len(demos))
    for i in range(len(demos)):
        others = np.flatnonzero((grasp == grasp[i]) & (np.arange(len(demos)) != i))
        if len(others) == 0:  # the only demo of its grasp: compare with every other demo's mean
            others = np.flatnonzero(np.arange(len(demos)) != i)
        reference = motions_arr[others].mean(axis=0)
        dtw[i] = dtw_ndim.distance(motions_arr[i].astype(np.double), reference.astype(np.double), use_c=True)
    duration = np.array([(len(s) - 1) / r for s, r in zip(demos, rates_hz, strict=True)])
    peak = np.array([np.abs(np.diff(s, axis=0)).max() * r for s, r in zip(demos, rates_hz, strict=True)])
    starts = np.stack([s[0] for s in demos])
    start_offset = np.linalg.norm(starts - np.median(starts, axis=0), axis=1)
    measures = {
        "path": (dtw, lambda v, m: f"its path is {v / m:.1f}× as far (DTW) from its grasp's other demos as usual"),
        "duration": (duration, lambda v, m: f"it lasts {v:.1f} s (median {m:.1f} s)"),
        "speed": (peak, lambda v, m: f"a joint reaches {v:.2f} rad/s (median peak {m:.2f})"),
        "start": (start_offset, lambda v, m: f"it starts {v:.2f} rad from the others' start (median {m:.2f})"),
    }
    scores = {name: robust_z(values) for name, (values, _) in measures.items()}
    out = []
    for i in range(len(demos)):
        reasons = [
            describe(values[i], float(np.median(values)))
            for name, (values, describe) in measures.items()
            if scores[name][i] >= FLAG_AT
        ]
        out.append(Suspicion(float(max(scores[name][i] for name in measures)), reasons))
    return out
