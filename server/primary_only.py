"""What only the primary process and the job workers import: training, the simulator, the 3D view
and report figures. An API process keeps them out (``keep_primary_only_out``): each costs it tens
to hundreds of MB, and it has two cores' worth of siblings. A request whose answer needs one of
them (predict with a model whose method generates with torch, a model file of the torch format)
raises ``NeedsPrimary`` where the import would happen, and the app answers it from the primary."""

from __future__ import annotations

import sys
from importlib.abc import MetaPathFinder

PRIMARY_ONLY = ("torch", "pybullet", "viser", "trimesh", "yourdfpy", "diffusers", "matplotlib")


class NeedsPrimary(ModuleNotFoundError):
    """Raised in an API process where a primary-only library would be imported. A
    ModuleNotFoundError, so a library that merely tries one (``try: import matplotlib``) takes it
    as absent."""

    code = "needs_primary"


class _KeepOut(MetaPathFinder):
    def find_spec(self, fullname: str, path, target=None):
        top = fullname.partition(".")[0]
        if top in PRIMARY_ONLY:
            raise NeedsPrimary(f"this needs {top}, which only the primary process holds", name=fullname)
        return None


def keep_primary_only_out() -> None:
    """From now on, importing any of ``PRIMARY_ONLY`` in this process raises ``NeedsPrimary``
    (those imported already stay: a module in ``sys.modules`` is never looked for again)."""
    if not any(isinstance(finder, _KeepOut) for finder in sys.meta_path):
        sys.meta_path.insert(0, _KeepOut())
