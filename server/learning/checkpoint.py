"""Self-describing model files: everything needed to rebuild a model is in its file.

A generator checkpoint holds its method's name and state (for a network: the architecture, the
weights and the normalisation statistics; for the others their fitted parameters and settings),
plus free-form metadata (arm, input mode, held-out targets, training history).
It loads on CPU with ``torch.load(weights_only=True)``: no pickled code, only tensors and plain data.
"""

from __future__ import annotations

import io
import pickle
from pathlib import Path
from typing import Any

import numpy as np
import torch

from server.fileio import atomic_write
from server.learning.hand_selector import HandSelector
from server.learning.methods import METHODS, TrajectoryGenerator

GENERATOR_FORMAT = "teachbench-generator/2"
SELECTOR_FORMAT = "teachbench-hand-selector/1"


def _tensors(value):
    """Arrays inside a generator's state as tensors, so ``weights_only`` loading accepts them."""
    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(value))
    if isinstance(value, dict):
        return {k: _tensors(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_tensors(v) for v in value]
    return value


def save_generator(path: Path, generator: TrajectoryGenerator, meta: dict[str, Any]) -> str:
    """Write ``generator`` (any registered method) with ``meta`` (JSON-like) to ``path``; returns
    the file's sha256."""
    state = _tensors(generator.state())
    payload = {"format": GENERATOR_FORMAT, "kind": generator.kind, "state": state, "meta": meta}
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    return atomic_write(path, buffer.getvalue())


def load_generator(path: Path) -> tuple[TrajectoryGenerator, dict[str, Any]]:
    """Rebuild a generator from its file alone; returns it and its metadata."""
    payload = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(payload, dict) or payload.get("format") != GENERATOR_FORMAT:
        raise ValueError(f"{path.name}: not a teachbench generator checkpoint ({GENERATOR_FORMAT})")
    if payload["kind"] not in METHODS:
        raise ValueError(f"{path.name}: generator method {payload['kind']!r} is not one this version knows")
    return METHODS[payload["kind"]].load(payload["state"]), payload["meta"]


def save_hand_selector(path: Path, selector: HandSelector, meta: dict[str, Any]) -> str:
    """Write the fitted selector (scikit-learn pipeline, CV table) with ``meta``; returns sha256."""
    return atomic_write(path, pickle.dumps({"format": SELECTOR_FORMAT, "selector": selector, "meta": meta}))


def load_hand_selector(path: Path) -> tuple[HandSelector, dict[str, Any]]:
    """Only for files this program wrote: unpickling runs code named in the file."""
    payload = pickle.loads(path.read_bytes())
    if not isinstance(payload, dict) or payload.get("format") != SELECTOR_FORMAT:
        raise ValueError(f"{path.name}: not a teachbench hand-selector file")
    return payload["selector"], payload["meta"]
