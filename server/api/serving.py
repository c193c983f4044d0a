"""What predict serves now, for each arm and the hand selector: which model, since when, why."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import ERRORS, SessionDep, SessionRoute
from server.api.schemas import ServingPublic, ServingsPublic
from server.domain import decisions

router = APIRouter(prefix="/api/serving", tags=["models"], responses=ERRORS, route_class=SessionRoute)


@router.get("", response_model=ServingsPublic)
def serving(session: SessionDep) -> ServingsPublic:
    """One row per role: a new model serves only when none of its role is accepted; a rejected or
    withdrawn one that served hands back to the model that served before it."""
    rows = [ServingPublic(**row) for row in decisions.serving_now(session)]
    return ServingsPublic(data=rows, count=len(rows))
