"""Self-describing model files: everything needed to rebuild a model is in its file.

A generator checkpoint holds its method's name and state (for a network: the architecture, the
weights and the normalisation statistics; for the others their fitted parameters and settings),
plus free-form metadata (arm, input mode, held-out targets, training history). Both kinds of
file are an ``.npz`` of arrays with a JSON header, read with ``allow_pickle=False``: no pickled
code, and no torch needed to read one (an API process serves without it).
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
from pydantic import ValidationError

from server.core.files import atomic_write
from server.learning.hand_selector import HandSelector
from server.learning.methods import METHODS, TrajectoryGenerator
from server.learning.specs import GeneratorMeta

GENERATOR_FORMAT = "teachbench-generator/3"
TORCH_GENERATOR_FORMAT = "teachbench-generator/2"  # torch.save's, before 2026-12-25: still read
SELECTOR_FORMAT = "teachbench-hand-selector/3"
# /2 (before 2026-12-24) learnt on the pixel features only and has none of /3's added fields.
SELECTOR_FORMATS = ("teachbench-hand-selector/2", SELECTOR_FORMAT)


ARRAY = "__array__"  # in a generator file's JSON header: {ARRAY: name} stands for the array of that name


def _split(value: Any, arrays: dict[str, np.ndarray]) -> Any:
    """A generator's state as plain JSON, each array moved into ``arrays`` and named in its place."""
    if isinstance(value, np.ndarray):
        name = f"a{len(arrays)}"
        arrays[name] = np.ascontiguousarray(value)
        return {ARRAY: name}
    if isinstance(value, dict):
        return {str(k): _split(v, arrays) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_split(v, arrays) for v in value]
    return value


def _join(value: Any, arrays: dict[str, np.ndarray]) -> Any:
    if isinstance(value, dict):
        if set(value) == {ARRAY}:
            return arrays[value[ARRAY]]
        return {k: _join(v, arrays) for k, v in value.items()}
    if isinstance(value, list):
        return [_join(v, arrays) for v in value]
    return value


def save_generator(path: Path, generator: TrajectoryGenerator, meta: GeneratorMeta) -> str:
    """Write ``generator`` (any registered method) with ``meta`` to ``path`` as an ``.npz``: its
    state's arrays, and a JSON header with the rest; returns the file's sha256."""
    arrays: dict[str, np.ndarray] = {}
    header = {
        "format": GENERATOR_FORMAT,
        "kind": generator.kind,
        "state": _split(generator.state(), arrays),
        "meta": meta.model_dump(mode="json"),
    }
    buffer = io.BytesIO()
    np.savez(buffer, header=np.array(json.dumps(header)), **arrays)  # type: ignore[arg-type]
    return atomic_write(path, buffer.getvalue())


def _read_generator_file(path: Path) -> dict[str, Any]:
    """The header of a generator file, its state's arrays back in place; a file of the torch
    format (``/2``, before 2026-12-25) is read with torch, its tensors as arrays."""
    try:
        with zipfile.ZipFile(path) as archive:
            names = set(archive.namelist())
    except (OSError, zipfile.BadZipFile) as error:
        raise ValueError(f"{path.name}: not a teachbench generator checkpoint ({GENERATOR_FORMAT})") from error
    if "header.npy" not in names:
        return _read_torch_generator_file(path)
    try:
        with np.load(path, allow_pickle=False) as stored:
            header = json.loads(str(stored["header"]))
            arrays = {name: stored[name] for name in stored.files if name != "header"}
        if not isinstance(header, dict) or header.get("format") != GENERATOR_FORMAT:
            raise ValueError(header.get("format") if isinstance(header, dict) else None)
        return header | {"state": _join(header["state"], arrays)}
    except (OSError, ValueError, KeyError, TypeError, RecursionError, zipfile.BadZipFile) as error:
        raise ValueError(f"{path.name}: not a teachbench generator checkpoint ({GENERATOR_FORMAT})") from error


def _read_torch_generator_file(path: Path) -> dict[str, Any]:
    import torch  # only for files written before the format left torch

    def as_arrays(value: Any) -> Any:
        if isinstance(value, torch.Tensor):
            return value.numpy()
        if isinstance(value, dict):
            return {k: as_arrays(v) for k, v in value.items()}
        if isinstance(value, list | tuple):
            return [as_arrays(v) for v in value]
        return value

    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises a dozen kinds for a file that is not its own
        raise ValueError(f"{path.name}: not a teachbench generator checkpoint ({GENERATOR_FORMAT})") from error
    if not isinstance(payload, dict) or payload.get("format") != TORCH_GENERATOR_FORMAT:
        raise ValueError(f"{path.name}: not a teachbench generator checkpoint ({GENERATOR_FORMAT})")
    return as_arrays(payload)


def load_generator(path: Path) -> tuple[TrajectoryGenerator, GeneratorMeta]:
    """Rebuild a generator from its file alone; returns it and its metadata."""
    payload = _read_generator_file(path)
    if payload.get("kind") not in METHODS:
        raise ValueError(f"{path.name}: generator method {payload.get('kind')!r} is not one this version knows")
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
        if isinstance(value, np.ndarray):
            array = value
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
