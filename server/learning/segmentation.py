"""Lin et al.'s automatic segmentation: an SVM over sliding windows, trained from a few demos whose
segments the user labelled, proposes the segments of every other demo.

A window is resampled to a fixed length (the paper aligns windows by DTW for the same purpose) and
described by its joint angles and velocities and its place in the demo; an RBF SVM labels it with
the segment its centre lies in. The paper's score map becomes a dynamic programme: the proposed
split points are those that, keeping the segments in their taught order, agree best with the
SVM's per-window scores.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from server.learning.template import motion_span, resample
from server.robot.kinematics import Arm, arm_fk

if TYPE_CHECKING:
    from sklearn.pipeline import Pipeline

WINDOW_S = 0.4  # our choice: the paper leaves the width to the user
HOP_S = 0.1
WINDOW_POINTS = 8
OUTSIDE = "(none)"  # time no segment covers


@dataclass(frozen=True)
class SegmentedDemo:
    samples: np.ndarray  # (T,5)
    rate_hz: float
    segments: list[dict]  # [{name, start_s, end_s}]


def window_centres(samples: np.ndarray, rate_hz: float) -> np.ndarray:
    """``(W,)`` times (s) of the windows' centres, every ``HOP_S`` across the demo."""
    duration = (len(samples) - 1) / rate_hz
    return np.arange(0.0, duration + 1e-9, HOP_S)


def window_features(samples: np.ndarray, rate_hz: float) -> np.ndarray:
    """``(W, WINDOW_POINTS·10 + 1)``: per window its joints and velocities, resampled to a fixed
    length, and its centre's phase in the demo (0..1)."""
    samples = np.asarray(samples, float)
    duration = max((len(samples) - 1) / rate_hz, 1e-9)
    times = np.arange(len(samples)) / rate_hz
    velocity = np.gradient(samples, 1.0 / rate_hz, axis=0)
    rows = []
    for centre in window_centres(samples, rate_hz):
        inside = np.flatnonzero(np.abs(times - centre) <= WINDOW_S / 2)
        piece = np.concatenate([samples[inside], velocity[inside]], axis=1)
        rows.append(np.concatenate([resample(piece, WINDOW_POINTS).ravel(), [centre / duration]]))
    return np.array(rows)


def window_labels(demo: SegmentedDemo) -> np.ndarray:
    """``(W,)`` the segment each window's centre lies in, or OUTSIDE."""
    labels = []
    for centre in window_centres(demo.samples, demo.rate_hz):
        inside = [s["name"] for s in demo.segments if s["start_s"] <= centre <= s["end_s"]]
        labels.append(inside[0] if inside else OUTSIDE)
    return np.array(labels, dtype=object)


def segment_order(demos: list[SegmentedDemo]) -> list[str]:
    """The order the labelled demos put their segments in (the most common one)."""
    orders = Counter(tuple(s["name"] for s in sorted(d.segments, key=lambda s: s["start_s"])) for d in demos)
    return list(orders.most_common(1)[0][0])


@dataclass
class Segmenter:
    classifier: Pipeline  # scaler + RBF SVC
    order: list[str]  # the segments in the order a demo goes through them

    def propose(self, samples: np.ndarray, rate_hz: float) -> list[dict]:
        """Segments ``[{name, start_s, end_s}]`` for one demo, in the taught order."""
        features = window_features(samples, rate_hz)
        centres = window_centres(samples, rate_hz)
        classes = list(self.classifier.classes_)
        scores = np.atleast_2d(self.classifier.decision_function(features))
        if len(classes) == 2:  # binary SVC gives one column: the second class's margin
            scores = np.column_stack([-scores[:, 0], scores[:, 0]])
        sequence = [OUTSIDE, *[x for name in self.order for x in (name, OUTSIDE)]]
        column = [classes.index(name) if name in classes else None for name in sequence]
        per_state = np.stack([scores[:, c] if c is not None else np.full(len(features), -1e3) for c in column], 1)
        try:
            path = monotone_path(per_state)
        except ValueError:  # shorter than one window per segment: nothing sensible to propose
            return []
        duration = (len(samples) - 1) / rate_hz
        out = []
        for state, name in enumerate(sequence):
            if name == OUTSIDE:
                continue
            windows = np.flatnonzero(path == state)
            if len(windows):
                start = max(0.0, centres[windows[0]] - HOP_S / 2)
                end = min(duration, centres[windows[-1]] + HOP_S / 2)
                out.append({"name": name, "start_s": round(float(start), 3), "end_s": round(float(end), 3)})
        return out


def monotone_path(scores: np.ndarray) -> np.ndarray:
    """``(W,)`` the state of each window for scores ``(W,K)``, K odd: states visited in order
    0..K−1, where only the OUTSIDE gaps (even indices) may be skipped, maximising the summed score.
    ValueError when there are fewer windows than segments."""
    windows, states = scores.shape
    best = np.full((windows, states), -np.inf)
    came = np.zeros((windows, states), int)
    best[0, 0], best[0, 1] = scores[0, 0], scores[0, 1]
    for w in range(1, windows):
        for k in range(states):
            options = [(best[w - 1, k], k)]
            if k >= 1:
                options.append((best[w - 1, k - 1], k - 1))
            if k >= 2 and k % 2 == 1:  # from one segment straight into the next, no gap between
                options.append((best[w - 1, k - 2], k - 2))
            value, origin = max(options)
            best[w, k], came[w, k] = value + scores[w, k], origin
    last = states - 1 if best[-1, states - 1] >= best[-1, states - 2] else states - 2
    if not np.isfinite(best[-1, last]):
        raise ValueError(f"{windows} windows are too few for {states // 2} segments")
    path = [last]
    for w in range(windows - 1, 0, -1):
        path.append(came[w, path[-1]])
    return np.array(path[::-1])


def fit_segmenter(demos: list[SegmentedDemo], c: float = 10.0) -> Segmenter:
    """From labelled demos (each with at least one segment); ValueError with fewer than two."""
    from sklearn.pipeline import make_pipeline  # scikit-learn: where a segmenter is fitted
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    labelled = [d for d in demos if d.segments]
    if len(labelled) < 2:
        raise ValueError(f"segmenting needs at least two demos with labelled segments, got {len(labelled)}")
    features = np.concatenate([window_features(d.samples, d.rate_hz) for d in labelled])
    labels = np.concatenate([window_labels(d) for d in labelled])
    classifier = make_pipeline(StandardScaler(), SVC(C=c, kernel="rbf", gamma="scale"))
    classifier.fit(features, labels.astype(str))
    return Segmenter(classifier, segment_order(labelled))


def boundaries(segments: list[dict]) -> list[float]:
    return sorted(t for s in segments for t in (s["start_s"], s["end_s"]))


def held_out_scores(demos: list[SegmentedDemo], most: int = 12) -> dict:
    """Leave one labelled demo out at a time (the first ``most`` of them): the proposal's boundary
    error (s, each labelled boundary against the proposed boundary nearest it) and the per-window
    accuracy."""
    labelled = [d for d in demos if d.segments]
    if len(labelled) < 3:
        return {"demos": len(labelled), "boundary_error_s": None, "window_accuracy": None}
    errors, hits, total = [], 0, 0
    for i, demo in enumerate(labelled[:most]):
        segmenter = fit_segmenter(labelled[:i] + labelled[i + 1 :])
        proposal = segmenter.propose(demo.samples, demo.rate_hz)
        proposed = boundaries(proposal)
        for t in boundaries(demo.segments):
            errors.append(min((abs(t - p) for p in proposed), default=(len(demo.samples) - 1) / demo.rate_hz))
        predicted = window_labels(SegmentedDemo(demo.samples, demo.rate_hz, proposal))
        truth = window_labels(demo)
        hits += int((predicted == truth).sum())
        total += len(truth)
    return {
        "demos": len(labelled),
        "boundary_error_s": float(np.mean(errors)),
        "boundary_error_p90_s": float(np.percentile(errors, 90)),
        "window_accuracy": hits / total,
    }


def teacher_segments(arm: Arm, samples: np.ndarray, rate_hz: float) -> list[dict]:
    """How a careful teacher segments a grasp demo: "reach" while the hand travels, "grasp" from
    where it comes within 4 cm of where it ends until it stops (the simulated teacher's labels, for
    benchmarks and tests of the segmenter)."""
    start, end = motion_span(samples, rate_hz)
    hand = arm_fk(arm, samples)[0]
    near = np.flatnonzero(np.linalg.norm(hand - hand[-1], axis=1) < 0.04)
    close = int(near[near >= start][0])
    return [
        {"name": "reach", "start_s": round(start / rate_hz, 3), "end_s": round(close / rate_hz, 3)},
        {"name": "grasp", "start_s": round(close / rate_hz, 3), "end_s": round(end / rate_hz, 3)},
    ]
