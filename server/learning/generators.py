"""Trajectory generators (thesis §3.3, §4.3): recurrent networks, input (observation, J₀) → (S,5).

The networks map normalised inputs ``(B,F)`` to normalised trajectories ``(B,S,5)``;
``Generator`` pairs one with its ``Normaliser`` and works in radians. Training is in ``train.py``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Literal

import numpy as np
import torch
from numba import njit
from torch import nn

RecurrentKind = Literal["gru", "gru-m2m", "lstm"]
RECURRENT_KINDS: tuple[RecurrentKind, ...] = ("gru", "gru-m2m", "lstm")
JOINTS = 5


@dataclass(frozen=True)
class GeneratorConfig:
    """Architecture of a generator; the thesis's GRU is 2 layers × 40 units, its LSTM 3 layers."""

    kind: RecurrentKind = "gru"
    input_size: int = 9
    steps: int = 25
    hidden: int = 40
    layers: int = 2


def default_config(kind: RecurrentKind, input_size: int, steps: int) -> GeneratorConfig:
    return GeneratorConfig(kind=kind, input_size=input_size, steps=steps, layers=3 if kind == "lstm" else 2)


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


@dataclass(frozen=True)
class FewRowsGRU:
    """A one-to-many GRU's forward pass, compiled, for the few rows a predict asks: the same
    weights and maths as ``OneToMany`` with ``nn.GRU``, unrolled as a wavefront.

    Why: for one row, ATen dispatches some 750 tiny ops (every layer's every step: a matmul, the
    gate slices and activations), about 0.8 ms. Here each step advances every layer at once
    (layer l on time step w − l) with one matmul of all layers' states against ``mixing``: 26
    steps, about 0.09 ms (in numpy, 9 calls a step, 0.23 ms). Large batches stay with torch,
    whose kernels win there.
    """

    mixing: np.ndarray  # (L·H, 4·L·H) states → gate pre-activations [r | z | n from input | n from state]
    from_input: np.ndarray  # (F, 4·L·H) the constant input's share (layer 0 only)
    bias: np.ndarray  # (4·L·H,)
    head_weight: np.ndarray  # (H, 5)
    head_bias: np.ndarray  # (5,)
    layers: int
    hidden: int
    steps: int

    @classmethod
    def of(cls, network: OneToMany) -> FewRowsGRU:
        rnn = network.rnn
        layers, hidden = rnn.num_layers, rnn.hidden_size
        width = layers * hidden

        def weight(name: str) -> np.ndarray:
            return getattr(rnn, name).detach().cpu().numpy().astype(np.float32)

        def gate(kind: int, layer: int) -> slice:  # kind: 0 r, 1 z, 2 n from input, 3 n from state
            return slice(kind * width + layer * hidden, kind * width + (layer + 1) * hidden)

        mixing = np.zeros((width, 4 * width), np.float32)
        from_input = np.zeros((rnn.input_size, 4 * width), np.float32)
        bias = np.zeros(4 * width, np.float32)
        for layer in range(layers):
            # nn.GRU stacks each weight's rows as (r, z, n), hidden rows each
            w_ih, w_hh = weight(f"weight_ih_l{layer}"), weight(f"weight_hh_l{layer}")
            b_ih, b_hh = weight(f"bias_ih_l{layer}"), weight(f"bias_hh_l{layer}")
            own = slice(layer * hidden, (layer + 1) * hidden)
            below = slice((layer - 1) * hidden, layer * hidden)
            for kind in range(3):
                rows = slice(kind * hidden, (kind + 1) * hidden)
                state_kind = 3 if kind == 2 else kind  # r and z add both shares; n keeps them apart
                mixing[own, gate(state_kind, layer)] = w_hh[rows].T
                if layer == 0:
                    from_input[:, gate(kind, layer)] = w_ih[rows].T
                else:
                    mixing[below, gate(kind, layer)] += w_ih[rows].T
                bias[gate(kind, layer)] += b_ih[rows]
                bias[gate(state_kind, layer)] += b_hh[rows]
        head = network.head
        return cls(
            mixing,
            from_input,
            bias,
            head.weight.detach().cpu().numpy().T.astype(np.float32),
            head.bias.detach().cpu().numpy().astype(np.float32),
            layers,
            hidden,
            network.steps,
        )

    def __call__(self, inputs: np.ndarray) -> np.ndarray:
        """Normalised inputs ``(B,F)`` → normalised trajectories ``(B,S,5)``, as ``OneToMany``."""
        constant = inputs.astype(np.float32) @ self.from_input + self.bias
        top = _top_layer_states(constant, self.mixing, self.layers, self.hidden, self.steps)
        return top @ self.head_weight + self.head_bias


@njit(cache=True, nogil=True)
def _top_layer_states(constant: np.ndarray, mixing: np.ndarray, layers: int, hidden: int, steps: int) -> np.ndarray:
    """``FewRowsGRU``'s wavefront: the top layer's states ``(B,S,H)``, from the gate pre-activations'
    constant share ``constant`` ``(B,4·L·H)`` (the input's and the biases') and ``mixing``."""
    rows, width = constant.shape[0], layers * hidden
    one, two = np.float32(1.0), np.float32(2.0)
    state = np.zeros((rows, width), np.float32)
    gates = np.empty((rows, 4 * width), np.float32)
    top = np.empty((rows, steps, hidden), np.float32)
    for wave in range(steps + layers - 1):
        np.dot(state, mixing, gates)
        for row in range(rows):
            for j in range(width):
                reset = one / (one + math.exp(-(gates[row, j] + constant[row, j])))
                update = one / (one + math.exp(-(gates[row, width + j] + constant[row, width + j])))
                n_in = gates[row, 2 * width + j] + constant[row, 2 * width + j]
                n_state = gates[row, 3 * width + j] + constant[row, 3 * width + j]
                # n = tanh(n from input + r · n from state), by its exponential: libm's tanhf takes
                # five times as long as expf, and in float32 this form is as close to tanh, absolutely
                new = one - two / (one + math.exp(two * (n_in + reset * n_state)))
                state[row, j] = new + update * (state[row, j] - new)  # h' = n + z · (h − n)
            if wave < layers - 1:
                state[row, (wave + 1) * hidden :] = 0.0  # layers above have not begun: their state stays h₀ = 0
            else:
                top[row, wave - layers + 1] = state[row, width - hidden :]
    return top


def load_compiled() -> None:
    """Compile ``FewRowsGRU``'s wavefront, or load it from numba's cache on disk (seconds the first
    time on a machine), before a server answers its first predict."""
    _top_layer_states(np.zeros((1, 4), np.float32), np.zeros((1, 4), np.float32), 1, 1, 1)


def build_network(config: GeneratorConfig) -> nn.Module:
    return ManyToMany(config) if config.kind == "gru-m2m" else OneToMany(config)


@dataclass(frozen=True)
class Normaliser:
    """Zero-mean, unit-spread scaling of inputs ``(F,)`` and of outputs per step and joint ``(S,5)``."""

    input_mean: np.ndarray
    input_std: np.ndarray
    output_mean: np.ndarray
    output_std: np.ndarray

    @classmethod
    def fit(cls, inputs: np.ndarray, trajectories: np.ndarray) -> Normaliser:
        """From training inputs ``(N,F)`` and trajectories ``(N,S,5)``."""
        floor = 1e-6  # a constant column (e.g. one observation) must not divide by zero
        return cls(
            inputs.mean(axis=0),
            np.maximum(inputs.std(axis=0), floor),
            trajectories.mean(axis=0),
            np.maximum(trajectories.std(axis=0), floor),
        )

    def as_dict(self) -> dict[str, list]:
        return {k: np.asarray(v, float).tolist() for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, data: dict[str, list]) -> Normaliser:
        return cls(**{k: np.asarray(v, np.float32) for k, v in data.items()})

    def inputs(self, raw: np.ndarray) -> np.ndarray:
        return ((raw - self.input_mean) / self.input_std).astype(np.float32)

    def outputs(self, raw: np.ndarray) -> np.ndarray:
        return ((raw - self.output_mean) / self.output_std).astype(np.float32)

    def first_step(self, starts: np.ndarray) -> np.ndarray:
        """J₀ ``(N,5)`` in the units of output step 0 (what a many-to-many net is started from)."""
        return ((starts - self.output_mean[0]) / self.output_std[0]).astype(np.float32)

    def restore(self, normalised: np.ndarray) -> np.ndarray:
        return normalised * self.output_std + self.output_mean


FEW_ROWS = 16  # up to this many rows, FewRowsGRU is faster than torch's nn.GRU


@dataclass
class Generator:
    """A trained network with its normalisation: raw inputs (observation features, J₀) → radians."""

    config: GeneratorConfig
    network: nn.Module
    normaliser: Normaliser
    # The network's weights as they are when the Generator is made (after training).
    few_rows: FewRowsGRU | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        network = self.network
        self.few_rows = None
        if isinstance(network, OneToMany) and isinstance(network.rnn, nn.GRU):
            self.few_rows = FewRowsGRU.of(network)

    @property
    def kind(self) -> str:
        return self.config.kind

    def state(self) -> dict:
        weights = {k: v.detach().cpu() for k, v in self.network.state_dict().items()}
        return {
            "config": asdict(self.config),
            "shapes": {k: list(v.shape) for k, v in weights.items()},
            "normalisation": self.normaliser.as_dict(),
            "state_dict": weights,
        }

    @classmethod
    def from_state(cls, state: dict) -> Generator:
        config = GeneratorConfig(**state["config"])
        network = build_network(config)
        network.load_state_dict(state["state_dict"])
        network.eval()
        return cls(config, network, Normaliser.from_dict(state["normalisation"]))

    def generate(self, inputs: np.ndarray, batch: int = 8192) -> np.ndarray:
        """Inputs ``(N,F)`` (J₀ in the last five columns) → trajectories ``(N,S,5)`` in radians."""
        inputs = np.atleast_2d(np.asarray(inputs, np.float32))
        if self.few_rows is not None and len(inputs) <= FEW_ROWS:
            return self.normaliser.restore(self.few_rows(self.normaliser.inputs(inputs)))
        return self._generate_with_torch(inputs, batch)

    @torch.inference_mode()  # no autograd bookkeeping at all
    def _generate_with_torch(self, inputs: np.ndarray, batch: int) -> np.ndarray:
        self.network.eval()
        out = []
        for i in range(0, len(inputs), batch):
            chunk = inputs[i : i + batch]
            x = torch.from_numpy(self.normaliser.inputs(chunk))
            first = torch.from_numpy(self.normaliser.first_step(chunk[:, -JOINTS:]))
            out.append(self.network(x, first).numpy())
        return self.normaliser.restore(np.concatenate(out)) if out else np.zeros((0, self.config.steps, JOINTS))
