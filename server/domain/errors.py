"""Looking rows up, refused with NotFound; the refusals themselves are ``server.core.errors``'."""

from __future__ import annotations

from typing import TypeVar

from sqlalchemy.orm import Session

from server.core.errors import Conflict, Forbidden, Invalid, NotFound, RobotFailed, Stale, Throttled, Unauthenticated
from storage.models import storable_id

T = TypeVar("T")
R = TypeVar("R")

__all__ = [
    "Conflict",
    "Forbidden",
    "Invalid",
    "NotFound",
    "RobotFailed",
    "Stale",
    "Throttled",
    "Unauthenticated",
    "get_or_raise",
    "row_or_raise",
]


def get_or_raise(session: Session, table: type[T], item_id: int) -> T:
    """The row of ``table`` with ``item_id``, or NotFound naming both."""
    return row_or_raise(session.get(table, item_id) if storable_id(item_id) else None, table, item_id)


def row_or_raise(row: R | None, table: type, item_id: int) -> R:
    """``row``, read as ``table``'s with ``item_id``; NotFound naming both if there was none."""
    if row is None:
        raise NotFound(f"no {getattr(table, '__tablename__', table.__name__)} with id {item_id}")
    return row
