"""The refusals a domain operation can answer with (the API maps each to one status code)."""

from __future__ import annotations

from typing import TypeVar

from sqlalchemy.orm import Session

from storage.models import storable_id

T = TypeVar("T")
R = TypeVar("R")


class NotFound(LookupError):
    """No row with that id (404)."""

    code = "not_found"


class Conflict(RuntimeError):
    """The request is well-formed but clashes with the stored state (409). ``code`` says which
    clash, for a client to act on without reading the message (``duplicate_motion``,
    ``duplicate_target``; ``conflict`` for the others)."""

    code = "conflict"

    def __init__(self, message: str, code: str | None = None) -> None:
        super().__init__(message)
        if code is not None:
            self.code = code


class Invalid(ValueError):
    """The request asks for what cannot be done as things are (422): a cube off the bench, a
    mark the camera does not see, a recording in which the arm did not move. (A malformed file or
    value is a FormatError.)"""

    code = "invalid"


class Stale(RuntimeError):
    """The request was made against a version of a row that has changed since (412)."""

    code = "stale"


def get_or_raise(session: Session, table: type[T], item_id: int) -> T:
    """The row of ``table`` with ``item_id``, or NotFound naming both."""
    return row_or_raise(session.get(table, item_id) if storable_id(item_id) else None, table, item_id)


def row_or_raise(row: R | None, table: type, item_id: int) -> R:
    """``row``, read as ``table``'s with ``item_id``; NotFound naming both if there was none."""
    if row is None:
        raise NotFound(f"no {getattr(table, '__tablename__', table.__name__)} with id {item_id}")
    return row
