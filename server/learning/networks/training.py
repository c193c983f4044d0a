"""Training a network: Adam, mini-batches, a validation split, early stopping; and the recurrent
generators' training on it."""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from server.learning.generators import JOINTS, Generator, GeneratorConfig, Normaliser
from server.learning.networks.recurrent import build_network
from server.learning.training import HEARTBEAT_BATCHES, EpochReport, Heartbeat, Progress, TrainConfig, validation_split


def resolve_device(name: str) -> torch.device:
    """``auto`` → CUDA when this process has a GPU, else the CPU; ``cuda`` without one is an error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise ValueError("device 'cuda' asked for, but this worker has no CUDA GPU")
    return torch.device(name)


@dataclass(frozen=True)
class TrainingTensors:
    """A training set ready for ``fit_network``: the split, the normaliser fitted on the training
    rows, and inputs ``(N,F)`` and trajectories ``(N,S,5)`` normalised, on the training device."""

    train_rows: np.ndarray
    val_rows: np.ndarray
    normaliser: Normaliser
    device: torch.device
    x: torch.Tensor
    y: torch.Tensor


def training_tensors(inputs: np.ndarray, trajectories: np.ndarray, config: TrainConfig) -> TrainingTensors:
    """What every torch method does before its first epoch: refuse fewer than two rows, seed torch,
    split, fit the normaliser on the training rows, convert everything once (an epoch only
    indexes these tensors)."""
    if len(inputs) < 2:
        raise ValueError("training needs at least two rows")
    torch.manual_seed(config.seed)
    train_rows, val_rows = validation_split(len(inputs), config)
    normaliser = Normaliser.fit(inputs[train_rows], trajectories[train_rows])
    device = resolve_device(config.device)
    x = torch.from_numpy(normaliser.inputs(inputs)).to(device)
    y = torch.from_numpy(normaliser.outputs(trajectories)).to(device)
    return TrainingTensors(train_rows, val_rows, normaliser, device, x, y)


def train_generator(
    architecture: GeneratorConfig,
    inputs: np.ndarray,
    trajectories: np.ndarray,
    config: TrainConfig | None = None,
    progress: Progress | None = None,
    heartbeat: Heartbeat | None = None,
) -> tuple[Generator, list[EpochReport]]:
    """Fit a generator to inputs ``(N,F)`` → trajectories ``(N,S,5)``; returns the best epoch's net.

    Losses are mean squared errors in normalised units (``fit_network`` says how it trains).
    """
    config = config or TrainConfig()
    prepared = training_tensors(inputs, trajectories, config)
    normaliser, x, y = prepared.normaliser, prepared.x, prepared.y
    first = torch.from_numpy(normaliser.first_step(inputs[:, -JOINTS:])).to(prepared.device)
    network = build_network(architecture)
    teacher_forced = architecture.kind == "gru-m2m"

    def batch_loss(batch: torch.Tensor) -> torch.Tensor:
        target = y[batch]
        return torch.nn.functional.mse_loss(network(x[batch], first[batch], target if teacher_forced else None), target)

    def validation_loss(rows: torch.Tensor) -> float:
        return _validation_loss(network, x, y, first, rows)

    history = fit_network(
        network, batch_loss, validation_loss, prepared.train_rows, prepared.val_rows, config, progress, heartbeat
    )
    return Generator.of_network(architecture, network, normaliser), history


def fit_network(
    network: torch.nn.Module,
    batch_loss: Callable[[torch.Tensor], torch.Tensor],
    validation_loss: Callable[[torch.Tensor], float],
    train_rows: np.ndarray,
    val_rows: np.ndarray,
    config: TrainConfig,
    progress: Progress | None = None,
    heartbeat: Heartbeat | None = None,
) -> list[EpochReport]:
    """Adam over shuffled mini-batches of ``train_rows`` (``batch_loss`` of a batch's row indices,
    on ``config.device``), early-stopped on ``validation_loss`` of ``val_rows``; leaves the best
    epoch's weights in ``network``, on the CPU, in eval mode.

    ``progress`` is called after every epoch; an exception raised from it (a cancelled job) stops
    training and propagates; ``heartbeat`` is called every few mini-batches for the same purpose,
    so a cancel takes effect within seconds even when an epoch is long.
    """
    torch.set_num_threads(config.threads)
    device = resolve_device(config.device)
    network.to(device)
    train_index = torch.from_numpy(train_rows).to(device)
    val_index = torch.from_numpy(val_rows).to(device)
    optimiser = torch.optim.Adam(network.parameters(), lr=config.learning_rate)
    best_loss, best_state, stale = float("inf"), copy.deepcopy(network.state_dict()), 0
    history: list[EpochReport] = []
    started = time.perf_counter()
    for epoch in range(1, config.max_epochs + 1):
        network.train()
        total = 0.0
        shuffled = train_index[torch.randperm(len(train_index)).to(device)]
        for step, batch in enumerate(shuffled.split(config.batch_size)):
            if heartbeat is not None and step % HEARTBEAT_BATCHES == 0:
                heartbeat()
            loss = batch_loss(batch)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            total += loss.item() * len(batch)
        network.eval()
        with torch.no_grad():
            validation = validation_loss(val_index)
        report = EpochReport(
            epoch, config.max_epochs, total / len(train_index), validation, time.perf_counter() - started
        )
        history.append(report)
        if progress is not None:
            progress(report)
        if validation < best_loss:
            best_loss, best_state, stale = validation, copy.deepcopy(network.state_dict()), 0
        else:
            stale += 1
        if stale >= config.patience or report.elapsed_s > config.max_seconds:
            break
    network.load_state_dict(best_state)
    network.to("cpu")
    network.eval()
    return history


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
