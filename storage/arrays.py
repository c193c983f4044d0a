"""Small arrays in database rows: float32 bytes plus their shape."""

from __future__ import annotations

import json

import numpy as np


def encode_array(values: np.ndarray) -> tuple[bytes, str]:
    """``values`` → (float32 little-endian bytes, shape as JSON)."""
    array = np.ascontiguousarray(values, dtype="<f4")
    return array.tobytes(), json.dumps(list(array.shape))


def decode_array(blob: bytes, shape: str) -> np.ndarray:
    return np.frombuffer(blob, dtype="<f4").reshape(json.loads(shape)).astype(np.float64)
