"""A user's verdict on a model after trying it (Skoglund & Duckett's train → recall → decide)."""

from __future__ import annotations

import contextlib
from datetime import UTC, datetime
from typing import Any, Literal

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from server.domain.errors import Invalid, get_or_raise
from server.robot.kinematics import ARMS
from server.serving import (
    NoModel,
    of_role,
    role_of,
    serve_after_decision,
    serving_change,
    serving_row,
    urdf_while_calibrated,
)
from storage.db import lock_rows
from storage.models import Model

Decision = Literal["accepted", "rejected"]


def decide(session: Session, model_id: int, decision: Decision | None, note: str, by: str) -> Model:
    """Accept or reject a model (``None`` withdraws the verdict), and record what predict serves
    after it, why and who (``by``). At most one model is accepted per arm (and one hand selector): accepting one
    withdraws the acceptance of the one before."""
    model = get_or_raise(session, Model, model_id)
    held = urdf_while_calibrated(session, model) if decision == "accepted" else None
    if held and not note.strip():
        raise Invalid(f"decision_note: {held}")
    # Two verdicts on one role at once run one after the other, each recording what serves after it.
    lock_rows(session, Model, list(session.scalars(of_role(select(Model.id), model.arm))))
    session.refresh(model)
    try:
        served_before: Model | None = serving_row(session, model.arm)
    except NoModel:
        served_before = None
    if decision == "accepted":
        session.execute(
            of_role(update(Model), model.arm)
            .where(Model.decision == "accepted", Model.id != model.id)
            .values(decision=None, decided_at=datetime.now(UTC))
        )
    model.decision, model.decision_note = decision, note
    model.decided_at, model.decided_by = datetime.now(UTC), by
    session.flush()
    serve_after_decision(session, model, served_before)
    session.commit()
    return model


def serving_now(session: Session) -> list[dict]:
    """For each role (each arm's generator, the hand selector): the model predict serves, since
    when and why (model fields None when nothing is trained for it)."""
    out: list[dict[str, Any]] = []
    for arm in (*ARMS, None):
        try:
            model = serving_row(session, arm)
        except NoModel as error:
            out.append({"role": role_of(arm), "model_id": None, "kind": None, "since": None, "reason": str(error)})
            continue
        change = serving_change(session, arm)
        if change is not None and change.model_id == model.id:
            since, reason, by = change.at, change.reason, change.by
        elif model.decision == "accepted":
            since, by = model.decided_at or model.created_at, model.decided_by
            reason = f"accepted by {by or 'the user'}"
        else:
            since, reason, by = model.created_at, "the newest not rejected, and none is accepted", model.created_by
        out.append(
            {"role": role_of(arm), "model_id": model.id, "kind": model.kind, "since": since, "reason": reason, "by": by}
        )
    return out


def serving_ids(session: Session) -> set[int]:
    """The ids of the models predict serves now: one generator per arm and the hand selector."""
    ids = set()
    for arm in (*ARMS, None):
        with contextlib.suppress(NoModel):  # nothing trained for that role yet
            ids.add(serving_row(session, arm).id)
    return ids
