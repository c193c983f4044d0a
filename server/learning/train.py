"""Training a trajectory generator: Adam, mini-batches, a validation split, early stopping."""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from server.learning.generators import JOINTS, Generator, GeneratorConfig, Normaliser, build_network


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings; the thesis used Adam with lr 1e-3."""

    learning_rate: float = 1e-3
    batch_size: int = 512
    max_epochs: int = 60
    patience: int = 8  # epochs without a better validation loss before stopping
    validation_fraction: float = 0.1
    max_seconds: float = 600.0
    seed: int = 0
    threads: int = 2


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


def train_generator(
    architecture: GeneratorConfig,
    inputs: np.ndarray,
    trajectories: np.ndarray,
    config: TrainConfig | None = None,
    progress: Progress | None = None,
    heartbeat: Heartbeat | None = None,
) -> tuple[Generator, list[EpochReport]]:
    """Fit a generator to inputs ``(N,F)`` → trajectories ``(N,S,5)``; returns the best epoch's net.

    Losses are mean squared errors in normalised units. ``progress`` is called after every epoch;
    an exception raised from it (a cancelled job) stops training and propagates; ``heartbeat`` is
    called every few mini-batches for the same purpose, so a cancel takes effect within seconds
    even when an epoch is long.
    """
    config = config or TrainConfig()
    if len(inputs) < 2:
        raise ValueError("training needs at least two rows")
    torch.manual_seed(config.seed)
    torch.set_num_threads(config.threads)
    train_rows, val_rows = validation_split(len(inputs), config)
    normaliser = Normaliser.fit(inputs[train_rows], trajectories[train_rows])
    # Everything is converted once; an epoch only indexes these tensors.
    x = torch.from_numpy(normaliser.inputs(inputs))
    y = torch.from_numpy(normaliser.outputs(trajectories))
    first = torch.from_numpy(normaliser.first_step(inputs[:, -JOINTS:]))
    train_index = torch.from_numpy(train_rows)
    val_index = torch.from_numpy(val_rows)

    network = build_network(architecture)
    optimiser = torch.optim.Adam(network.parameters(), lr=config.learning_rate)
    teacher_forced = architecture.kind == "gru-m2m"
    best_loss, best_state, stale = float("inf"), copy.deepcopy(network.state_dict()), 0
    history: list[EpochReport] = []
    started = time.perf_counter()
    for epoch in range(1, config.max_epochs + 1):
        network.train()
        total = 0.0
        shuffled = train_index[torch.randperm(len(train_index))]
        for step, batch in enumerate(shuffled.split(config.batch_size)):
            if heartbeat is not None and step % HEARTBEAT_BATCHES == 0:
                heartbeat()
            target = y[batch]
            predicted = network(x[batch], first[batch], target if teacher_forced else None)
            loss = torch.nn.functional.mse_loss(predicted, target)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            total += loss.item() * len(batch)
        validation_loss = _validation_loss(network, x, y, first, val_index)
        report = EpochReport(
            epoch, config.max_epochs, total / len(train_index), validation_loss, time.perf_counter() - started
        )
        history.append(report)
        if progress is not None:
            progress(report)
        if validation_loss < best_loss:
            best_loss, best_state, stale = validation_loss, copy.deepcopy(network.state_dict()), 0
        else:
            stale += 1
        if stale >= config.patience or report.elapsed_s > config.max_seconds:
            break
    network.load_state_dict(best_state)
    network.eval()
    return Generator(architecture, network, normaliser), history


@torch.no_grad()
def _validation_loss(
    network: torch.nn.Module, x: torch.Tensor, y: torch.Tensor, first: torch.Tensor, rows: torch.Tensor
) -> float:
    """Free-running loss (no teacher forcing): what the generator will do when used."""
    network.eval()
    total = 0.0
    for batch in rows.split(8192):
        total += torch.nn.functional.mse_loss(network(x[batch], first[batch]), y[batch], reduction="sum").item()
    return total / (len(rows) * y.shape[1] * y.shape[2])
