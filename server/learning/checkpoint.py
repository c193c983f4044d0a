"""Self-describing model files: everything needed to rebuild a model is in its file.

A generator checkpoint holds its method's name and state (for a network: the architecture, the
weights and the normalisation statistics; for the others their fitted parameters and settings),
plus free-form metadata (arm, input mode, held-out targets, training history).
It loads on CPU with ``torch.load(weights_only=True)``: no pickled code, only tensors and plain data.
A hand-selector file is an ``.npz`` of the SVM's arrays with a JSON header (``allow_pickle=False``).
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from dataclasses import fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from pydantic import ValidationError

from server.core.files import atomic_write
from server.learning.hand_selector import HandSelector
from server.learning.methods import METHODS, TrajectoryGenerator
from server.learning.specs import GeneratorMeta

GENERATOR_FORMAT = "teachbench-generator/2"
SELECTOR_FORMAT = "teachbench-hand-selector/3"
# /2 (before 2026-12-24) learnt on the pixel features only and has none of /3's added fields.
SELECTOR_FORMATS = ("teachbench-hand-selector/2", SELECTOR_FORMAT)


def _tensors(value):
    """Arrays inside a generator's state as tensors, so ``weights_only`` loading accepts them."""
    if isinstance(value, np.ndarray):
        return torch.from_numpy(np.ascontiguousarray(value))
    if isinstance(value, dict):
        return {k: _tensors(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_tensors(v) for v in value]
    return value


def save_generator(path: Path, generator: TrajectoryGenerator, meta: GeneratorMeta) -> str:
    """Write ``generator`` (any registered method) with ``meta`` to ``path``; returns the file's
    sha256."""
    state = _tensors(generator.state())
    payload = {"format": GENERATOR_FORMAT, "kind": generator.kind, "state": state, "meta": meta.model_dump(mode="json")}
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    return atomic_write(path, buffer.getvalue())


def load_generator(path: Path) -> tuple[TrajectoryGenerator, GeneratorMeta]:
    """Rebuild a generator from its file alone; returns it and its metadata."""
    payload = torch.load(path, map_location="cpu", weights_only=True)
    if not isinstance(payload, dict) or payload.get("format") != GENERATOR_FORMAT:
        raise ValueError(f"{path.name}: not a teachbench generator checkpoint ({GENERATOR_FORMAT})")
    if payload["kind"] not in METHODS:
        raise ValueError(f"{path.name}: generator method {payload['kind']!r} is not one this version knows")
    try:
        meta = GeneratorMeta.model_validate(payload["meta"])
    except ValidationError as error:
        raise ValueError(f"{path.name}: its metadata is not a {GENERATOR_FORMAT} generator's: {error}") from error
    return METHODS[payload["kind"]].load(payload["state"]), meta


# The selector's plain values, kept in the file's JSON header (the rest are arrays).
SELECTOR_HEADER = (
    "intercept", "c_values", "gamma_values", "best_c", "best_gamma", "best_accuracy",
    "inputs", "robot", "new_views_accuracy", "new_placements_accuracy",
)  # fmt: skip


def save_hand_selector(path: Path, selector: HandSelector, meta: dict[str, Any]) -> str:
    """Write the fitted selector's arrays and CV table with ``meta`` (JSON-like) as an ``.npz``;
    returns the file's sha256."""
    arrays = {f.name: getattr(selector, f.name) for f in fields(HandSelector)}
    header = {"format": SELECTOR_FORMAT, "meta": meta}
    for name in SELECTOR_HEADER:
        header[name] = arrays.pop(name)
    buffer = io.BytesIO()
    np.savez(buffer, header=np.array(json.dumps(header)), **arrays)
    return atomic_write(path, buffer.getvalue())


def load_hand_selector(path: Path) -> tuple[HandSelector, dict[str, Any]]:
    """Rebuild a selector from its file alone (arrays and JSON: nothing in it runs)."""
    if path.suffix == ".pkl":
        raise ValueError(
            f"{path.name}: a hand selector pickled by teachbench before 2026-12; pickles are no longer "
            "loaded (they run code): train the hand selector again (a train job with model svm)"
        )
    try:
        with np.load(path, allow_pickle=False) as stored:
            header = json.loads(str(stored["header"]))
            arrays = {name: stored[name] for name in stored.files if name != "header"}
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as error:
        raise ValueError(f"{path.name}: not a teachbench hand-selector file ({SELECTOR_FORMAT})") from error
    if header.get("format") not in SELECTOR_FORMATS:
        raise ValueError(f"{path.name}: not a teachbench hand-selector file ({SELECTOR_FORMAT})")
    meta = header.pop("meta")
    del header["format"]
    header["c_values"], header["gamma_values"] = tuple(header["c_values"]), tuple(header["gamma_values"])
    return HandSelector(**header, **arrays), meta


def state_fingerprint(generator: TrajectoryGenerator) -> str:
    """sha256 of a generator's fitted state (its arrays' bytes and its settings, in order): equal
    for two models exactly when their weights are, whatever their files' other contents."""
    digest = hashlib.sha256()

    def feed(value: Any) -> None:
        if isinstance(value, np.ndarray | torch.Tensor):
            array = value.detach().cpu().numpy() if isinstance(value, torch.Tensor) else value
            digest.update(f"{array.dtype}{array.shape}".encode())
            digest.update(np.ascontiguousarray(array).tobytes())
        elif isinstance(value, dict):
            for key in sorted(value):
                digest.update(str(key).encode())
                feed(value[key])
        elif isinstance(value, list | tuple):
            for item in value:
                feed(item)
        else:
            digest.update(repr(value).encode())

    feed(generator.state())
    return digest.hexdigest()
