"""Self-describing model files: everything needed to rebuild a model is in its file.

A generator checkpoint holds the architecture, the weights, the normalisation statistics and the
tensor shapes, plus free-form metadata (arm, input mode, held-out targets, training history).
It loads on CPU with ``torch.load(weights_only=True)``: no pickled code, only tensors and plain data.
"""

from __future__ import annotations

import io
import pickle
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch

from server.fileio import atomic_write
from server.learning.generators import Generator, GeneratorConfig, Normaliser, build_network
from server.learning.hand_selector import HandSelector

GENERATOR_FORMAT = "teachbench-generator/1"
SELECTOR_FORMAT = "teachbench-hand-selector/1"


def save_generator(path: Path, generator: Generator, meta: dict[str, Any]) -> str:
    """Write ``generator`` with ``meta`` (JSON-like) to ``path``; returns the file's sha256."""
    state = {k: v.detach().cpu() for k, v in generator.network.state_dict().items()}
    payload = {
        "format": GENERATOR_FORMAT,
        "config": asdict(generator.config),
        "shapes": {k: list(v.shape) for k, v in state.items()},
        "normalisation": generator.normaliser.as_dict(),
        "state_dict": state,
        "meta": meta,
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    return atomic_write(path, buffer.getvalue())


def load_generator(path: Path) -> tuple[Generator, dict[str, Any]]:
    """Rebuild a generator from its file alone; returns it (in eval mode) and its metadata."""
    payload = torch.load(path, map_location="cpu", weights_only=True)
    if payload.get("format") != GENERATOR_FORMAT:
        raise ValueError(f"{path.name}: not a teachbench generator checkpoint")
    config = GeneratorConfig(**payload["config"])
    network = build_network(config)
    network.load_state_dict(payload["state_dict"])
    network.eval()
    return Generator(config, network, Normaliser.from_dict(payload["normalisation"])), payload["meta"]


def save_hand_selector(path: Path, selector: HandSelector, meta: dict[str, Any]) -> str:
    """Write the fitted selector (scikit-learn pipeline, CV table) with ``meta``; returns sha256."""
    return atomic_write(path, pickle.dumps({"format": SELECTOR_FORMAT, "selector": selector, "meta": meta}))


def load_hand_selector(path: Path) -> tuple[HandSelector, dict[str, Any]]:
    """Only for files this program wrote: unpickling runs code named in the file."""
    payload = pickle.loads(path.read_bytes())
    if not isinstance(payload, dict) or payload.get("format") != SELECTOR_FORMAT:
        raise ValueError(f"{path.name}: not a teachbench hand-selector file")
    return payload["selector"], payload["meta"]
