"""Trajectory generators (thesis §3.3, §4.3): recurrent networks, input (observation, J₀) → (S,5).

The networks map normalised inputs ``(B,F)`` to normalised trajectories ``(B,S,5)``;
``Generator`` pairs one's weights with its ``Normaliser`` and works in radians. The networks
(torch) are in ``networks/recurrent.py`` and are built only when a batch needs them: a predict's
few rows of a one-to-many GRU run here, in numpy and numba. Training is in ``networks/training.py``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Literal

import numpy as np
from numba import njit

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
    def of(cls, weights: dict[str, np.ndarray], config: GeneratorConfig) -> FewRowsGRU:
        """From a one-to-many GRU's weights (``nn.GRU``'s and the head's, by their state-dict names)."""
        layers, hidden = config.layers, config.hidden
        width = layers * hidden

        def weight(name: str) -> np.ndarray:
            return np.asarray(weights[name], np.float32)

        def gate(kind: int, layer: int) -> slice:  # kind: 0 r, 1 z, 2 n from input, 3 n from state
            return slice(kind * width + layer * hidden, kind * width + (layer + 1) * hidden)

        mixing = np.zeros((width, 4 * width), np.float32)
        from_input = np.zeros((config.input_size, 4 * width), np.float32)
        bias = np.zeros(4 * width, np.float32)
        for layer in range(layers):
            # nn.GRU stacks each weight's rows as (r, z, n), hidden rows each
            w_ih, w_hh = weight(f"rnn.weight_ih_l{layer}"), weight(f"rnn.weight_hh_l{layer}")
            b_ih, b_hh = weight(f"rnn.bias_ih_l{layer}"), weight(f"rnn.bias_hh_l{layer}")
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
        head_weight, head_bias = weight("head.weight").T, weight("head.bias")
        return cls(mixing, from_input, bias, head_weight, head_bias, layers, hidden, config.steps)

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
    """A trained network's weights with its normalisation: raw inputs (observation features, J₀) →
    radians. The torch network is built from the weights the first time a batch needs it."""

    config: GeneratorConfig
    weights: dict[str, np.ndarray]  # the network's state dict, as arrays
    normaliser: Normaliser
    few_rows: FewRowsGRU | None = field(init=False, repr=False, compare=False)
    _network: object = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        self.few_rows = FewRowsGRU.of(self.weights, self.config) if self.config.kind == "gru" else None

    @classmethod
    def of_network(cls, config: GeneratorConfig, network, normaliser: Normaliser) -> Generator:
        """From a trained ``nn.Module`` (``networks/recurrent.py``), which it keeps."""
        weights = {k: v.detach().cpu().numpy().copy() for k, v in network.state_dict().items()}
        generator = cls(config, weights, normaliser)
        generator._network = network
        return generator

    @property
    def kind(self) -> str:
        return self.config.kind

    @property
    def network(self):
        """The torch network (built and loaded on first use)."""
        if self._network is None:
            from server.learning.networks.recurrent import network_from_weights

            self._network = network_from_weights(self.config, self.weights)
        return self._network

    def state(self) -> dict:
        return {
            "config": asdict(self.config),
            "shapes": {k: list(v.shape) for k, v in self.weights.items()},
            "normalisation": self.normaliser.as_dict(),
            "state_dict": self.weights,
        }

    @classmethod
    def from_state(cls, state: dict) -> Generator:
        weights = {k: np.asarray(v, np.float32) for k, v in state["state_dict"].items()}
        return cls(GeneratorConfig(**state["config"]), weights, Normaliser.from_dict(state["normalisation"]))

    def generate(self, inputs: np.ndarray, batch: int = 8192) -> np.ndarray:
        """Inputs ``(N,F)`` (J₀ in the last five columns) → trajectories ``(N,S,5)`` in radians."""
        inputs = np.atleast_2d(np.asarray(inputs, np.float32))
        if self.few_rows is not None and len(inputs) <= FEW_ROWS:
            return self.normaliser.restore(self.few_rows(self.normaliser.inputs(inputs)))
        from server.learning.networks.recurrent import generate_in_batches

        return generate_in_batches(self.network, self.normaliser, inputs, batch, self.config.steps)
