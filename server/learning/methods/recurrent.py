"""Gao's recurrent generators (thesis §3.3, §4.3): the one-to-many GRU, its many-to-many variant
and the LSTM, trained by ``networks/training.py``."""

from __future__ import annotations

import numpy as np

from server.learning.generators import RECURRENT_KINDS, Generator, default_config
from server.learning.methods.base import FitContext, Method, register

SUMMARIES = {
    "gru": "one-to-many GRU, 2×40 (the thesis's generator)",
    "gru-m2m": "many-to-many GRU, 2×40, teacher-forced (thesis's comparison)",
    "lstm": "one-to-many LSTM, 3×40 (thesis's comparison)",
}


def _fit(kind: str):
    def fit(inputs: np.ndarray, trajectories: np.ndarray, context: FitContext):
        from server.learning.networks.training import train_generator  # torch: only where it trains

        architecture = default_config(kind, inputs.shape[1], trajectories.shape[1])  # type: ignore[arg-type]
        return train_generator(architecture, inputs, trajectories, context.config, context.progress, context.heartbeat)

    return fit


for _kind in RECURRENT_KINDS:
    register(Method(_kind, SUMMARIES[_kind], "Gao 2018, §3.3", _fit(_kind), Generator.from_state))
