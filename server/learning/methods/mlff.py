"""Skoglund & Duckett's ensemble of multi-layer feed-forward networks (MLFF).

One network per joint (the paper's structure), each mapping the standardised inputs to that
joint's whole trajectory; sigmoid hidden units and linear outputs, 4 hidden units (the paper's
choice by test SSE); an ensemble over seeds, averaged. scikit-learn trains them; the forward pass
is two matrix products, so a checkpoint holds only the weights.
"""

from __future__ import annotations

import warnings
from dataclasses import asdict, dataclass
from typing import Annotated

import numpy as np
from pydantic import ConfigDict, Field
from pydantic.dataclasses import dataclass as settings_dataclass

from server.learning.generators import JOINTS
from server.learning.methods.base import FitContext, Method, as_array, fit_in_one_pass, register, subsample


@settings_dataclass(frozen=True, config=ConfigDict(extra="forbid", strict=True))
class MLFFConfig:
    """MLFF's settings: a job's ``method_settings.mlff`` overrides these."""

    hidden: Annotated[int, Field(ge=1, le=1024, description="Hidden units (paper: 4).")] = 4
    ensemble: Annotated[int, Field(ge=1, le=100, description="Networks per joint, one per seed.")] = 3
    max_rows: Annotated[int, Field(ge=10, le=1000000, description="Rows trained on at most.")] = 6000
    max_iter: Annotated[int, Field(ge=1, le=100000, description="Optimiser iterations at most.")] = 300


@dataclass
class MLFFEnsemble:
    config: MLFFConfig
    input_mean: np.ndarray  # (F+5,)
    input_std: np.ndarray
    output_mean: np.ndarray  # (S,5)
    output_std: np.ndarray
    weights: list  # [joint][member] → (W1 (F+5,H), b1 (H,), W2 (H,S), b2 (S,))
    kind: str = "mlff"

    def generate(self, inputs: np.ndarray) -> np.ndarray:
        x = (np.atleast_2d(np.asarray(inputs, float)) - self.input_mean) / self.input_std
        out = np.empty((len(x), *self.output_mean.shape))
        for j, members in enumerate(self.weights):
            predictions = [
                (1.0 / (1.0 + np.exp(-(x @ w1 + b1)))) @ w2 + b2
                for w1, b1, w2, b2 in (map(as_array, m) for m in members)
            ]
            out[:, :, j] = np.mean(predictions, axis=0)
        return out * self.output_std + self.output_mean

    def state(self) -> dict:
        return {
            "config": asdict(self.config),
            "input_mean": self.input_mean,
            "input_std": self.input_std,
            "output_mean": self.output_mean,
            "output_std": self.output_std,
            "weights": self.weights,
        }

    @classmethod
    def from_state(cls, state: dict) -> MLFFEnsemble:
        weights = [[[as_array(a) for a in member] for member in joint] for joint in state["weights"]]
        return cls(
            MLFFConfig(**state["config"]),
            as_array(state["input_mean"]),
            as_array(state["input_std"]),
            as_array(state["output_mean"]),
            as_array(state["output_std"]),
            weights,
        )


def build(inputs: np.ndarray, trajectories: np.ndarray, context: FitContext, config: MLFFConfig | None = None):
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.neural_network import MLPRegressor  # on use: an API process lists methods without it

    config = config or MLFFConfig(**context.settings)
    rows = subsample(len(inputs), config.max_rows, context.config.seed)
    x, y = inputs[rows].astype(float), trajectories[rows].astype(float)
    input_mean, input_std = x.mean(axis=0), np.maximum(x.std(axis=0), 1e-6)
    output_mean, output_std = y.mean(axis=0), np.maximum(y.std(axis=0), 1e-6)
    xn, yn = (x - input_mean) / input_std, (y - output_mean) / output_std
    weights = []
    for j in range(JOINTS):
        members = []
        for member in range(config.ensemble):
            if context.heartbeat is not None:
                context.heartbeat()
            net = MLPRegressor(
                hidden_layer_sizes=(config.hidden,),
                activation="logistic",
                max_iter=config.max_iter,
                random_state=context.config.seed + member,
            )
            with warnings.catch_warnings():  # stopping at max_iter is the budget we chose, not a fault
                warnings.simplefilter("ignore", ConvergenceWarning)
                net.fit(xn, yn[:, :, j])
            members.append([net.coefs_[0], net.intercepts_[0], net.coefs_[1], net.intercepts_[1]])
        weights.append(members)
    return MLFFEnsemble(config, input_mean, input_std, output_mean, output_std, weights)


register(
    Method(
        "mlff",
        "ensemble of small feed-forward networks, one per joint (sigmoid, 4 hidden units)",
        "Skoglund & Duckett, §4.3",
        lambda inputs, trajectories, context: fit_in_one_pass(build, inputs, trajectories, context),
        MLFFEnsemble.from_state,
        settings=MLFFConfig,
    )
)
