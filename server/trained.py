"""The models predict serves (accepted, else newest not rejected), loaded once per file (by sha256)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.learning.checkpoint import load_generator, load_hand_selector
from server.learning.evaluate import ArmPolicy
from server.learning.hand_selector import HandSelector
from server.learning.pipeline import policy_from_meta
from storage.artifacts import ArtifactStore
from storage.models import Model


class NoModel(LookupError):
    """No model of a wanted kind has been trained yet."""


@lru_cache(maxsize=16)
def _generator(path: Path, sha256: str):
    return load_generator(path)


@lru_cache(maxsize=4)
def _selector(path: Path, sha256: str) -> HandSelector:
    return load_hand_selector(path)[0]


def serving_row(session: Session, arm: str | None) -> Model:
    """The model predict uses: for an arm, its generator (any method); for ``None``, the hand
    selector. The one the user accepted if any, else the newest one not rejected."""
    query = select(Model).where(Model.arm == arm if arm else Model.arm.is_(None))
    query = query.where(Model.kind != "svm") if arm else query.where(Model.kind == "svm")
    accepted = session.scalars(query.where(Model.decision == "accepted").order_by(Model.id.desc()).limit(1)).first()
    newest = session.scalars(
        query.where(Model.decision.is_(None) | (Model.decision != "rejected")).order_by(Model.id.desc()).limit(1)
    ).first()
    model = accepted or newest
    if model is None:
        what = f"{arm}-arm generator" if arm else "hand selector (svm)"
        raise NoModel(f"no trained {what} that is not rejected: run a train or pipeline job")
    return model


def serving_selector(session: Session, artifacts: ArtifactStore) -> tuple[HandSelector, Model]:
    row = serving_row(session, None)
    return _selector(artifacts.path(row.artifact), row.sha256), row


def serving_policy(session: Session, artifacts: ArtifactStore, arm: str) -> tuple[ArmPolicy, Model]:
    row = serving_row(session, arm)
    generator, meta = _generator(artifacts.path(row.artifact), row.sha256)
    return policy_from_meta(generator, meta), row


def generator_of(row: Model, artifacts: ArtifactStore):
    return _generator(artifacts.path(row.artifact), row.sha256)
