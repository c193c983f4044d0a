"""The generator interface, the registry, and what non-iterative methods share.

A generator maps inputs ``(N,F+5)`` (observation features, then the start posture J₀) to joint
trajectories ``(N,S,5)`` in radians; its ``state`` is arrays and plain data, everything its
checkpoint needs to rebuild it without pickled code.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from server.learning.template import Template
from server.learning.training import EpochReport, Heartbeat, Progress, TrainConfig, validation_split

SCORED_ROWS = 1000


class TrajectoryGenerator(Protocol):
    @property
    def kind(self) -> str:
        """The registry name of its method."""
        ...

    def generate(self, inputs: np.ndarray) -> np.ndarray:
        """Inputs ``(N,F+5)`` → trajectories ``(N,S,5)`` in radians, J₀ in the last five columns."""
        ...

    def state(self) -> dict[str, Any]:
        """Arrays and plain data: what ``Method.load`` rebuilds this generator from."""
        ...


def play_duration_s(generator: TrajectoryGenerator, template_duration_s: float) -> float:
    """How long a generated trajectory is played for: the template's duration, unless the method
    plans its own timing (a ``play_duration_s`` attribute, e.g. the next-state planner's)."""
    return float(getattr(generator, "play_duration_s", template_duration_s))


@dataclass(frozen=True)
class FitContext:
    """What a method may use besides the training rows."""

    template: Template  # the demonstrations' average: mean and spread (S,5), duration
    config: TrainConfig  # seed and validation split for all; epochs, batch size… for networks
    progress: Progress | None = None
    heartbeat: Heartbeat | None = None
    settings: dict[str, Any] = field(default_factory=dict)  # the method's own (its ``Method.settings``)


Fit = Callable[[np.ndarray, np.ndarray, FitContext], tuple[TrajectoryGenerator, list[EpochReport]]]


@dataclass(frozen=True)
class Method:
    name: str
    summary: str  # one line for the UI and the report
    source: str  # the paper (or library) it follows
    fit: Fit  # training rows inputs (N,F+5), trajectories (N,S,5) → generator, per-epoch history
    load: Callable[[dict[str, Any]], TrajectoryGenerator]
    goal_from: str | None = None  # what supplies its final posture for a new observation, if anything
    # Its own settings, a pydantic dataclass whose defaults are the method's (None: it has none a
    # job may change); validated where a job's params name them.
    settings: type | None = None

    def describe(self) -> dict[str, str | None]:
        return {"name": self.name, "summary": self.summary, "source": self.source, "goal_from": self.goal_from}


METHODS: dict[str, Method] = {}


def network_module_functions(module: str) -> tuple[Fit, Callable[[dict[str, Any]], TrajectoryGenerator]]:
    """A torch method's ``fit`` and ``load``: those of ``module`` (in ``server.learning.networks``),
    imported where the method trains or loads, so that a process which only lists methods or
    serves others (an API process) never imports torch."""

    def fit(inputs: np.ndarray, trajectories: np.ndarray, context: FitContext):
        return importlib.import_module(module).fit(inputs, trajectories, context)

    def load(state: dict[str, Any]) -> TrajectoryGenerator:
        return importlib.import_module(module).load(state)

    return fit, load


def register(method: Method) -> Method:
    if method.name in METHODS:
        raise ValueError(f"two generator methods named {method.name!r}")
    METHODS[method.name] = method
    return method


def fit_in_one_pass(
    build: Callable[[np.ndarray, np.ndarray, FitContext], TrajectoryGenerator],
    inputs: np.ndarray,
    trajectories: np.ndarray,
    context: FitContext,
) -> tuple[TrajectoryGenerator, list[EpochReport]]:
    """For methods fitted in closed form or by their own solver: the same validation split as the
    networks, ``build`` on the rest, and one history entry with both mean squared errors (rad²)."""
    start = time.perf_counter()
    if context.heartbeat is not None:
        context.heartbeat()
    train_rows, val_rows = validation_split(len(inputs), context.config)
    generator = build(inputs[train_rows], trajectories[train_rows], context)

    def mse(rows: np.ndarray) -> float:
        return float(np.mean((generator.generate(inputs[rows]) - trajectories[rows]) ** 2))

    scored = min(len(val_rows), SCORED_ROWS)  # enough for a loss figure; rollouts can be slow
    report = EpochReport(1, 1, mse(train_rows[:scored]), mse(val_rows[:scored]), time.perf_counter() - start)
    if context.progress is not None:
        context.progress(report)
    return generator, [report]


def subsample(count: int, limit: int, seed: int) -> np.ndarray:
    """Row indices: all ``count`` rows, or ``limit`` of them drawn without replacement."""
    if count <= limit:
        return np.arange(count)
    return np.sort(np.random.default_rng(seed).choice(count, limit, replace=False))


def as_array(value) -> np.ndarray:
    """A state entry (a tensor after a checkpoint round trip, or an array) as a float array."""
    return value.numpy() if hasattr(value, "numpy") else np.asarray(value)
