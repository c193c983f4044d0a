"""Every way of generating a trajectory, behind one interface and registered by name.

A method is one module in this package that calls ``register``; importing the package imports
them all, so the jobs, the CLI, the report and the web UI list a new method without being told.
"""

from __future__ import annotations

import importlib
import pkgutil

from server.learning.methods.base import METHODS, FitContext, Method, TrajectoryGenerator, register

for _module in pkgutil.iter_modules(__path__):
    importlib.import_module(f"{__name__}.{_module.name}")

__all__ = ["METHODS", "FitContext", "Method", "TrajectoryGenerator", "register"]
