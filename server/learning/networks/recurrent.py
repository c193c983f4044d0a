"""The recurrent generators' networks (thesis §3.3): inputs ``(B,F)`` normalised → trajectories
``(B,S,5)`` normalised."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from server.learning.generators import JOINTS, GeneratorConfig, Normaliser


class OneToMany(nn.Module):
    """The input is given once (repeated at every step); the recurrent stack emits the trajectory."""

    def __init__(self, config: GeneratorConfig) -> None:
        super().__init__()
        self.steps = config.steps
        rnn = nn.LSTM if config.kind == "lstm" else nn.GRU
        self.rnn = rnn(config.input_size, config.hidden, config.layers, batch_first=True)
        self.head = nn.Linear(config.hidden, JOINTS)  # no output activation: joint values are unbounded

    def forward(self, inputs: torch.Tensor, first: torch.Tensor, teacher: torch.Tensor | None = None) -> torch.Tensor:
        """``(B,F)`` → ``(B,S,5)``; ``first`` and ``teacher`` are unused (one signature for all)."""
        hidden, _ = self.rnn(inputs[:, None, :].expand(-1, self.steps, -1))
        return self.head(hidden)


class ManyToMany(nn.Module):
    """Each step sees the input and the previous step's joints (the sequence shifted by one).

    Trained with teacher forcing (the previous step is the true one); at inference its own output
    is fed back, so errors can build up towards the last steps — why the thesis prefers
    one-to-many.
    """

    def __init__(self, config: GeneratorConfig) -> None:
        super().__init__()
        self.steps = config.steps
        self.rnn = nn.GRU(config.input_size + JOINTS, config.hidden, config.layers, batch_first=True)
        self.head = nn.Linear(config.hidden, JOINTS)

    def forward(self, inputs: torch.Tensor, first: torch.Tensor, teacher: torch.Tensor | None = None) -> torch.Tensor:
        """``(B,F)`` → ``(B,S,5)``. ``first`` ``(B,5)`` is step 0's "previous" (J₀ in output units);
        ``teacher`` ``(B,S,5)`` the true trajectory when teacher forcing, else a free rollout."""
        if teacher is not None:
            previous = torch.cat([first[:, None], teacher[:, :-1]], dim=1)
            hidden, _ = self.rnn(torch.cat([inputs[:, None, :].expand(-1, self.steps, -1), previous], dim=2))
            return self.head(hidden)
        state = None
        previous_step = first
        outputs = []
        for _ in range(self.steps):
            hidden, state = self.rnn(torch.cat([inputs, previous_step], dim=1)[:, None], state)
            previous_step = self.head(hidden[:, 0])
            outputs.append(previous_step)
        return torch.stack(outputs, dim=1)


def build_network(config: GeneratorConfig) -> nn.Module:
    return ManyToMany(config) if config.kind == "gru-m2m" else OneToMany(config)


def network_from_weights(config: GeneratorConfig, weights: dict[str, np.ndarray]) -> nn.Module:
    network = build_network(config)
    network.load_state_dict({k: torch.from_numpy(np.ascontiguousarray(v)) for k, v in weights.items()})
    return network.eval()


@torch.inference_mode()  # no autograd bookkeeping at all
def generate_in_batches(
    network: nn.Module, normaliser: Normaliser, inputs: np.ndarray, batch: int, steps: int
) -> np.ndarray:
    """Raw inputs ``(N,F)`` float32 (J₀ in the last five columns) → trajectories ``(N,S,5)`` in radians."""
    network.eval()
    out = []
    for i in range(0, len(inputs), batch):
        chunk = inputs[i : i + batch]
        x = torch.from_numpy(normaliser.inputs(chunk))
        first = torch.from_numpy(normaliser.first_step(chunk[:, -JOINTS:]))
        out.append(network(x, first).numpy())
    return normaliser.restore(np.concatenate(out)) if out else np.zeros((0, steps, JOINTS))
