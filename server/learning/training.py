"""What every method's training shares, without torch: the optimisation settings, the seeded
validation split, and the per-epoch report. The networks' training loop is in
``networks/training.py``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings; the thesis used Adam with lr 1e-3. These defaults are the product's:
    the job params (``server.jobs.params.TrainingParams``) take theirs from here."""

    learning_rate: float = 1e-3
    batch_size: int = 512
    max_epochs: int = 12
    patience: int = 4  # epochs without a better validation loss before stopping
    validation_fraction: float = 0.1
    max_seconds: float = 1800.0  # a safety net: the best epoch so far is kept
    seed: int = 0
    threads: int = 2  # torch's CPU threads while training
    device: str = "auto"  # where networks train: auto (CUDA when there is one), cpu or cuda


DEFAULT_TRAINING = TrainConfig()


DEVICES = ("auto", "cpu", "cuda")


@dataclass(frozen=True)
class EpochReport:
    epoch: int
    max_epochs: int
    train_loss: float
    validation_loss: float
    elapsed_s: float


Progress = Callable[[EpochReport], None]
Heartbeat = Callable[[], None]  # called every HEARTBEAT_BATCHES; raise from it to stop at once
HEARTBEAT_BATCHES = 20


def validation_split(rows: int, config: TrainConfig) -> tuple[np.ndarray, np.ndarray]:
    """Training and validation row indices: a seeded shuffle, ``validation_fraction`` held back."""
    order = np.random.default_rng(config.seed).permutation(rows)
    n_val = max(1, round(config.validation_fraction * rows))
    return order[n_val:], order[:n_val]
