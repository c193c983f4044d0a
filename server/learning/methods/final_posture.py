"""The observation → final posture (J_T) regressor that the methods needing a goal share.

k nearest neighbours over the standardised observation features, distance-weighted, fitted on
the final postures of the training rows (the taught and synthesised grasps).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from server.learning.generators import JOINTS
from server.learning.methods.base import as_array

NEIGHBOURS = 4
NAME = f"{NEIGHBOURS}-nearest-neighbour regression (distance-weighted) on the observation features"


@dataclass
class FinalPostureRegressor:
    features: np.ndarray  # (K,F) one row per distinct observation
    postures: np.ndarray  # (K,5) the J_T grasped from it
    mean: np.ndarray  # (F,) standardisation
    std: np.ndarray  # (F,)

    def __post_init__(self) -> None:
        from sklearn.neighbors import KNeighborsRegressor  # on use: an API process lists methods without it

        self.model = KNeighborsRegressor(n_neighbors=min(NEIGHBOURS, len(self.features)), weights="distance")
        self.model.fit((self.features - self.mean) / self.std, self.postures)

    @classmethod
    def fit(cls, inputs: np.ndarray, trajectories: np.ndarray) -> FinalPostureRegressor:
        """From training rows: inputs ``(N,F+5)``, trajectories ``(N,S,5)``."""
        features = inputs[:, :-JOINTS].astype(float)
        distinct, first = np.unique(features, axis=0, return_index=True)
        postures = trajectories[first, -1].astype(float)
        return cls(distinct, postures, distinct.mean(axis=0), np.maximum(distinct.std(axis=0), 1e-6))

    def predict(self, features: np.ndarray) -> np.ndarray:
        """Observation features ``(N,F)`` → J_T ``(N,5)``."""
        return self.model.predict((np.asarray(features, float) - self.mean) / self.std)

    def state(self) -> dict:
        return {"features": self.features, "postures": self.postures, "mean": self.mean, "std": self.std}

    @classmethod
    def from_state(cls, state: dict) -> FinalPostureRegressor:
        return cls(*(as_array(state[k]).astype(float) for k in ("features", "postures", "mean", "std")))
