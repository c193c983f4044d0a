"""A user's verdict on a model after trying it (Skoglund & Duckett's train → recall → decide)."""

from __future__ import annotations

import contextlib
from datetime import UTC, datetime
from typing import Literal

from sqlalchemy import update
from sqlalchemy.orm import Session

from server.domain.errors import get_or_raise
from server.robot.kinematics import ARMS
from server.trained import NoModel, serving_row
from storage.models import Model

Decision = Literal["accepted", "rejected"]


def decide(session: Session, model_id: int, decision: Decision | None, note: str) -> Model:
    """Accept or reject a model (``None`` withdraws the verdict). At most one model is accepted per
    arm (and one hand selector): accepting one withdraws the acceptance of the one before."""
    model = get_or_raise(session, Model, model_id)
    if decision == "accepted":
        same_role = (Model.arm == model.arm) if model.arm else Model.arm.is_(None)
        role = same_role & ((Model.kind != "svm") if model.arm else (Model.kind == "svm"))
        session.execute(
            update(Model)
            .where(role, Model.decision == "accepted", Model.id != model.id)
            .values(decision=None, decided_at=datetime.now(UTC))
        )
    model.decision, model.decision_note = decision, note
    model.decided_at = datetime.now(UTC)
    session.commit()
    return model


def serving_ids(session: Session) -> set[int]:
    """The ids of the models predict serves now: one generator per arm and the hand selector."""
    ids = set()
    for arm in (*ARMS, None):
        with contextlib.suppress(NoModel):  # nothing trained for that role yet
            ids.add(serving_row(session, arm).id)
    return ids
