"""Skoglund & Duckett's minimum-distance classifier (MDC) as a trajectory generator.

Each taught grasp is a class whose mean vector is the mean of its observations' features; a new
observation goes to the class nearest in squared Euclidean distance (features standardised, so
pixels and radians weigh alike), and that grasp's demonstration is replayed, re-targeted by the
transform model to start where the arm is. The paper's interpolation between grid neighbours is
left out: our taught grasps are not on a full grid of the input space.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.learning.generators import JOINTS
from server.learning.methods.base import FitContext, Method, as_array, fit_in_one_pass, register
from server.learning.transform import transform_to_endpoints


@dataclass
class MinimumDistance:
    means: np.ndarray  # (K,F) each grasp's mean observation features
    demos: np.ndarray  # (K,S,5) each grasp's demonstration (its row started nearest the template)
    scale: np.ndarray  # (F,) feature standard deviations
    kind: str = "mdc"

    def classify(self, features: np.ndarray) -> np.ndarray:
        """``(N,F)`` → ``(N,)`` the nearest class."""
        x, m = features / self.scale, self.means / self.scale
        # argmax of xᵀm − ½mᵀm: the paper's decision function, equivalent to the nearest mean
        return np.argmax(x @ m.T - 0.5 * (m**2).sum(axis=1), axis=1)

    def generate(self, inputs: np.ndarray) -> np.ndarray:
        inputs = np.atleast_2d(np.asarray(inputs, float))
        owner = self.classify(inputs[:, :-JOINTS])
        out = np.empty((len(inputs), *self.demos.shape[1:]))
        for k in np.unique(owner):
            rows = owner == k
            ends = np.tile(self.demos[k, -1], (int(rows.sum()), 1))
            out[rows] = transform_to_endpoints(self.demos[k], inputs[rows, -JOINTS:], ends)
        return out

    def state(self) -> dict:
        return {"means": self.means, "demos": self.demos, "scale": self.scale}

    @classmethod
    def from_state(cls, state: dict) -> MinimumDistance:
        return cls(as_array(state["means"]), as_array(state["demos"]), as_array(state["scale"]))


def build(inputs: np.ndarray, trajectories: np.ndarray, context: FitContext) -> MinimumDistance:
    """Classes are the distinct final postures of the rows (one per taught or synthesised grasp)."""
    features, starts = inputs[:, :-JOINTS].astype(float), inputs[:, -JOINTS:].astype(float)
    finals, owner = np.unique(trajectories[:, -1].round(6), axis=0, return_inverse=True)
    means = np.stack([features[owner == k].mean(axis=0) for k in range(len(finals))])
    from_rest = np.linalg.norm(starts - context.template.mean[0], axis=1)
    demos = np.stack(
        [trajectories[np.flatnonzero(owner == k)[np.argmin(from_rest[owner == k])]] for k in range(len(finals))]
    )
    return MinimumDistance(means, demos.astype(float), np.maximum(features.std(axis=0), 1e-6))


register(
    Method(
        "mdc",
        "minimum-distance lookup: the nearest taught grasp's demonstration, re-targeted to the start",
        "Skoglund & Duckett, §4.2",
        lambda inputs, trajectories, context: fit_in_one_pass(build, inputs, trajectories, context),
        MinimumDistance.from_state,
    )
)
