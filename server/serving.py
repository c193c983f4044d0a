"""The models predict serves (accepted, else newest not rejected), loaded once per file (by sha256)."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from functools import cache, lru_cache
from types import MappingProxyType
from typing import NamedTuple, TypeVar

from sqlalchemy import select, union_all
from sqlalchemy.orm import Session

from server.learning.checkpoint import load_generator, load_hand_selector
from server.learning.hand_selector import HandSelector
from server.learning.pipeline import policy_from_meta
from server.learning.policy import ArmPolicy
from server.robot.kinematics import ARMS
from storage.artifacts import ArtifactStore
from storage.db import kept_until_commit, read_rows
from storage.models import Calibration, Model, ServingChange

T = TypeVar("T")


class NoModel(LookupError):
    """No model of a wanted kind has been trained yet."""

    code = "no_model"


# Keyed by the store, the artefact's name and its sha256 (an artefact never changes once written),
# so a served model costs no file-system call per predict: resolving its path took a fifth of a
# millisecond.
@lru_cache(maxsize=16)
def _generator(artifacts: ArtifactStore, relative: str, sha256: str):
    return load_generator(artifacts.path(relative))


@lru_cache(maxsize=16)
def _policy(artifacts: ArtifactStore, relative: str, sha256: str) -> ArmPolicy:
    return policy_from_meta(*_generator(artifacts, relative, sha256))


@lru_cache(maxsize=4)
def _selector(artifacts: ArtifactStore, relative: str, sha256: str) -> HandSelector:
    return load_hand_selector(artifacts.path(relative))[0]


def _load(row: Model | Served, artifacts: ArtifactStore, load: Callable[[ArtifactStore, str, str], T]) -> T:
    """A model row's artefact loaded; NoModel (409, with the reason) when this version cannot load
    it (a pickled selector from before 2026-12, a checkpoint of another format), not a crash."""
    try:
        return load(artifacts, row.artifact, row.sha256)
    except ValueError as error:
        raise NoModel(f"model {row.id} ({row.kind}) cannot be served: {error}") from None


SELECTOR_ROLE = "selector"  # the hand selector's role; an arm's generator's is the arm's name


def role_of(arm: str | None) -> str:
    return arm or SELECTOR_ROLE


def _what(arm: str | None) -> str:
    return f"{arm}-arm generator" if arm else "hand selector"


def of_role(query, arm: str | None):
    """``query`` over models narrowed to one role: an arm's generators, or (``None``) hand selectors."""
    query = query.where(Model.arm == arm if arm else Model.arm.is_(None))
    return query.where(Model.kind != "svm") if arm else query.where(Model.kind == "svm")


NOT_REJECTED = Model.decision.is_(None) | (Model.decision != "rejected")


def latest_change(query, arm: str | None):
    """``query`` (a select over ServingChange and Model, joined here) narrowed to the latest record
    for the role whose model is not rejected: the one that says what serves."""
    return (
        query.join_from(ServingChange, Model, Model.id == ServingChange.model_id)
        .where(ServingChange.role == role_of(arm), NOT_REJECTED)
        .order_by(ServingChange.id.desc())
        .limit(1)
    )


def serving_change(session: Session, arm: str | None) -> ServingChange | None:
    """The latest record of what serves for the role whose model is not rejected: why and since
    when the serving model serves (None before any was recorded)."""
    return session.scalars(latest_change(select(ServingChange), arm)).first()


class Served(NamedTuple):
    """What serving a model needs of its row (predict asks on every call: a few columns, one query)."""

    id: int
    kind: str
    artifact: str
    sha256: str
    decision: str | None


SERVED = (Model.id, Model.kind, Model.artifact, Model.sha256, Model.decision)


Recorded = Mapping[str, Served]  # role → the model its latest ServingChange names (roles with one)


def served(session: Session, arm: str | None, recorded: Recorded | None = None) -> Served:
    """The model predict uses: for an arm, its generator (any method); for ``None``, the hand
    selector. The one the latest ServingChange names that is not rejected (``recorded``, when
    the caller has already asked ``serving_records``); without any record (models stored outside
    a job), the accepted one, else the newest one not rejected."""
    if recorded is not None and role_of(arm) in recorded:
        return recorded[role_of(arm)]
    for candidates in _served_queries(arm)[0 if recorded is None else 1 :]:
        row = session.execute(candidates).first()
        if row is not None:
            return Served(*row)
    raise NoModel(f"no trained {_what(arm)} that is not rejected: run a train or pipeline job")


def serving_records(session: Session) -> Recorded:
    """What the latest ServingChange of every role names, in one query (predict needs two roles:
    a query each cost more than the GRU's forward pass), asked again only once something has
    been committed since (predict asks on every call; what serves seldom changes)."""
    return kept_until_commit(session, _read_records)


def _read_records(session: Session) -> Recorded:
    return MappingProxyType({role: Served(*row) for role, *row in read_rows(session, _records_query())})


@cache
def _records_query():
    latest = [latest_change(select(ServingChange.role, *SERVED), arm).subquery() for arm in (None, *ARMS)]
    return union_all(*(select(*table.c) for table in latest))


@cache
def _served_queries(arm: str | None) -> tuple:
    """``served``'s queries, in the order it asks them; built once (a statement is immutable)."""
    query = of_role(select(*SERVED), arm).order_by(Model.id.desc()).limit(1)
    return latest_change(select(*SERVED), arm), query.where(Model.decision == "accepted"), query.where(NOT_REJECTED)


def serving_row(session: Session, arm: str | None) -> Model:
    """The row of the model that ``served`` names."""
    return session.get(Model, served(session, arm).id)  # type: ignore[return-value]


def serve_new_models(session: Session, models: list[Model], job_id: int) -> None:
    """Models a job has just stored: each serves its role if none of the role is accepted (the
    newest then serves, as before), and that is recorded with why; an accepted one keeps serving.
    A model that plans with the URDF while the robot has a calibration does not serve unless the
    user accepts it: it would undo the calibration silently. Why is kept on its metrics."""
    for model in models:
        accepted = of_role(select(Model.id), model.arm).where(Model.decision == "accepted", Model.id != model.id)
        if session.scalars(accepted.limit(1)).first() is not None:
            continue
        held = urdf_while_calibrated(session, model)
        if held:
            model.metrics = {**model.metrics, "held_back": held}
            continue
        reason = f"trained by job {job_id}: the newest {_what(model.arm)}, and none is accepted"
        session.add(ServingChange(role=role_of(model.arm), model_id=model.id, reason=reason, by=model.created_by))


def urdf_while_calibrated(session: Session, model: Model) -> str | None:
    """Why ``model`` should not serve unasked: it plans with the URDF although the robot has a
    calibration (None: it plans with a calibration, or needs no robot model, or there is none)."""
    if "calibration_id" not in model.metrics or model.metrics["calibration_id"] is not None:
        return None
    newest = session.scalars(select(Calibration.id).order_by(Calibration.id.desc()).limit(1)).first()
    if newest is None:
        return None
    return (
        f"model {model.id} plans with the URDF while calibration {newest} exists: it serves only when "
        "accepted, with the reason in the decision's note"
    )


def serve_after_decision(session: Session, model: Model, served_before: Model | None) -> None:
    """Record what serves once the user has decided on ``model`` (already set, not yet
    committed); ``served_before``: what served for its role before the decision. Accepted: it
    serves. Rejected or withdrawn while it served: the model that served before it does, else the
    newest not rejected."""
    role, by = role_of(model.arm), model.decided_by
    if model.decision == "accepted":
        note = f": {model.decision_note}" if model.decision_note else ""
        session.add(ServingChange(role=role, model_id=model.id, reason=f"accepted by {by or 'the user'}{note}", by=by))
        return
    if served_before is None or served_before.id != model.id:
        return  # a verdict on a model that was not serving changes nothing predict does
    earlier = session.scalars(
        select(ServingChange.model_id)
        .join(Model, Model.id == ServingChange.model_id)
        .where(ServingChange.role == role, ServingChange.model_id != model.id, NOT_REJECTED)
        .order_by(ServingChange.id.desc())
        .limit(1)
    ).first()
    why = f"model {model.id} rejected" if model.decision == "rejected" else f"acceptance of model {model.id} withdrawn"
    if earlier is not None:
        reason = f"{why}: back to the {_what(model.arm)} that served before it"
        session.add(ServingChange(role=role, model_id=earlier, reason=reason, by=by))
        return
    newest = session.scalars(of_role(select(Model.id), model.arm).where(NOT_REJECTED).order_by(Model.id.desc())).first()
    if newest is not None:
        reason = f"{why}: none served before it, so the newest {_what(model.arm)} not rejected"
        session.add(ServingChange(role=role, model_id=newest, reason=reason, by=by))


def serving_selector(
    session: Session, artifacts: ArtifactStore, recorded: Recorded | None = None
) -> tuple[HandSelector, Served]:
    row = served(session, None, recorded)
    return _load(row, artifacts, _selector), row


def serving_policy(
    session: Session, artifacts: ArtifactStore, arm: str, recorded: Recorded | None = None
) -> tuple[ArmPolicy, Served]:
    """The arm's serving generator as it acts, built once per model file."""
    row = served(session, arm, recorded)
    return _load(row, artifacts, _policy), row


def generator_of(row: Model | Served, artifacts: ArtifactStore):
    return _load(row, artifacts, _generator)
