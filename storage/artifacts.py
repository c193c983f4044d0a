"""Large artefacts (datasets, checkpoints, reports, images) as files under ``<data_dir>/artifacts``.

Files are written to a temporary name, fsynced and renamed (``server.fileio.atomic_write``), and
referenced from their row by relative path and sha256; a file is removed only with its row.
"""

from __future__ import annotations

import shutil
import uuid
from pathlib import Path

from server.fileio import atomic_write


class ArtifactStore:
    def __init__(self, root: Path) -> None:
        self.root = root
        self.root.mkdir(parents=True, exist_ok=True)

    def new_dir(self, kind: str) -> str:
        """A fresh relative directory name for one job's outputs, e.g. ``models/3f2a…``."""
        return f"{kind}/{uuid.uuid4().hex}"

    def write(self, relative: str, data: bytes) -> str:
        """Store ``data`` at ``relative``; returns its sha256."""
        return atomic_write(self.path(relative), data)

    def path(self, relative: str) -> Path:
        path = (self.root / relative).resolve()
        if not path.is_relative_to(self.root.resolve()):
            raise ValueError(f"artifact path {relative!r} leaves the store")
        return path

    def remove(self, relative: str) -> None:
        path = self.path(relative)
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
