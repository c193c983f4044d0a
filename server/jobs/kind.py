"""What a job kind is, and the registry of them by name (as the generator methods have theirs).

A kind is one module in ``server/jobs/kinds/``: its params model, the function that runs it, its
rough cost and its checks against the stored data, registered with ``register``. The API, the job
runner, the CLI's options, the web UI's forms and the docs all read ``KINDS``; adding a kind is
adding its module.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from sqlalchemy.orm import Session

from server.jobs.data import JobProgress, Workspace
from server.jobs.params import JobParams
from server.jobs.snapshot import DataSnapshot

# The session, the job's workspace, its params, its progress, and the data it learns from (its
# snapshot: every kind reads the demos, targets and calibration from it, never from the session).
Runner = Callable[[Session, Workspace, Any, JobProgress, DataSnapshot], dict]
# A job's params and the number of usable targets per arm → None, or InvalidParams naming what the
# data cannot give (checked when the job is submitted, not minutes later in a worker).
DataCheck = Callable[[Any, dict[str, int]], None]
# A job's params → its rough seconds per stage on the 2-core machine the bench ran on.
Estimate = Callable[[Any], dict[str, float]]


def _no_check(params: Any, targets_per_arm: dict[str, int]) -> None:
    return None


def _no_estimate(params: Any) -> dict[str, float]:
    return {}


@dataclass(frozen=True)
class JobKind:
    """``form``: the page of the web UI that starts it (``pipeline``: a form built from its params
    model; ``models``: from the models ticked there; ``targets``: from the targets there; None: the
    API and the CLI only). ``position``: where it is listed, lowest first."""

    name: str
    params: type[JobParams]
    run: Runner
    estimate: Estimate = _no_estimate
    check: DataCheck = _no_check
    form: Literal["pipeline", "models", "targets"] | None = "pipeline"
    position: int = 100


KINDS: dict[str, JobKind] = {}


def register(kind: JobKind) -> JobKind:
    """Add ``kind`` to ``KINDS``, which stays in listing order (``position``, then name)."""
    if kind.name in KINDS:
        raise ValueError(f"job kind {kind.name!r} is registered twice")
    listed = sorted([*KINDS.values(), kind], key=lambda k: (k.position, k.name))
    KINDS.clear()
    KINDS.update({k.name: k for k in listed})
    return kind
