"""What the torch policies (``diffusion``, ``act``) share: a network over normalised inputs and
trajectories that says its own training loss and its own inference, trained by the generators'
loop (``fit_network``), generated in batches without gradients, and saved as config + sizes +
shapes + normalisation + weights so that the file alone rebuilds it."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any, Generic, Protocol, TypeVar

import numpy as np
import torch
from torch import nn

from server.learning.generators import JOINTS, Normaliser
from server.learning.methods.base import FitContext
from server.learning.networks.training import fit_network, training_tensors
from server.learning.training import EpochReport

ConfigT = TypeVar("ConfigT")


class PolicyNetwork(Protocol):
    """A policy's network: inputs ``(B,F)`` and trajectories ``(B,S,5)``, both normalised."""

    def training_loss(self, inputs: torch.Tensor, trajectories: torch.Tensor) -> torch.Tensor: ...

    def infer(self, inputs: torch.Tensor) -> torch.Tensor:
        """``(B,F)`` → ``(B,S,5)``; the same inputs give the same trajectory, in any batch."""
        ...


Build = Callable[[ConfigT, int, int], nn.Module]  # (config, input size F, steps S) → the network


@dataclass
class NetworkPolicy(Generic[ConfigT]):
    kind: str
    config: ConfigT
    input_size: int
    steps: int
    network: nn.Module
    normaliser: Normaliser

    @torch.inference_mode()  # no autograd bookkeeping at all: a predict's one row costs a third less
    def generate(self, inputs: np.ndarray, batch: int = 4096) -> np.ndarray:
        """Inputs ``(N,F)`` (J₀ in the last five columns) → trajectories ``(N,S,5)`` in radians."""
        inputs = np.atleast_2d(np.asarray(inputs, np.float32))
        self.network.eval()
        out = [
            self.network.infer(torch.from_numpy(self.normaliser.inputs(inputs[i : i + batch]))).numpy()  # type: ignore[operator]
            for i in range(0, len(inputs), batch)
        ]
        return self.normaliser.restore(np.concatenate(out)) if out else np.zeros((0, self.steps, JOINTS))

    def state(self) -> dict[str, Any]:
        weights = {k: v.detach().cpu().numpy().copy() for k, v in self.network.state_dict().items()}
        return {
            "config": asdict(self.config),  # type: ignore[call-overload]
            "input_size": self.input_size,
            "steps": self.steps,
            "shapes": {k: list(v.shape) for k, v in weights.items()},
            "normalisation": self.normaliser.as_dict(),
            "state_dict": weights,
        }


def fit_policy(
    kind: str, config: ConfigT, build: Build, inputs: np.ndarray, trajectories: np.ndarray, context: FitContext
) -> tuple[NetworkPolicy[ConfigT], list[EpochReport]]:
    """Train ``build(config, F, S)`` on inputs ``(N,F)`` → trajectories ``(N,S,5)`` with the
    generators' loop and validation split; validated on what ``infer`` makes (MSE, normalised)."""
    prepared = training_tensors(inputs, trajectories, context.config)
    x, y = prepared.x, prepared.y
    network = build(config, inputs.shape[1], trajectories.shape[1])

    def batch_loss(batch: torch.Tensor) -> torch.Tensor:
        return network.training_loss(x[batch], y[batch])  # type: ignore[operator]

    def validation_loss(rows: torch.Tensor) -> float:
        total = 0.0
        for chunk in rows.split(4096):
            made = network.infer(x[chunk])  # type: ignore[operator]
            total += torch.nn.functional.mse_loss(made, y[chunk], reduction="sum").item()
        return total / (len(rows) * y.shape[1] * y.shape[2])

    history = fit_network(
        network,
        batch_loss,
        validation_loss,
        prepared.train_rows,
        prepared.val_rows,
        context.config,
        context.progress,
        context.heartbeat,
    )
    return NetworkPolicy(kind, config, inputs.shape[1], trajectories.shape[1], network, prepared.normaliser), history


def policy_from_state(
    kind: str, state: dict[str, Any], config_type: Callable[..., ConfigT], build: Build
) -> NetworkPolicy[ConfigT]:
    """Rebuild a policy from ``NetworkPolicy.state``: the architecture from its config and sizes."""
    config = config_type(**state["config"])
    input_size, steps = int(state["input_size"]), int(state["steps"])
    network = build(config, input_size, steps)
    network.load_state_dict({k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in state["state_dict"].items()})
    network.eval()
    return NetworkPolicy(kind, config, input_size, steps, network, Normaliser.from_dict(state["normalisation"]))
