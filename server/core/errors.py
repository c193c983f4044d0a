"""The refusals an operation can answer with, each of one kind (the API maps each kind to one
status code). ``code`` says which refusal of its kind, for a client to act on without reading the
message (``duplicate_motion``, ``stale_plan``…); without one it is the kind's own."""

from __future__ import annotations


class Refused(Exception):
    code = "refused"

    def __init__(self, message: str, code: str | None = None) -> None:
        super().__init__(message)
        if code is not None:
            self.code = code


class NotFound(Refused, LookupError):
    """No row with that id (404)."""

    code = "not_found"


class Conflict(Refused, RuntimeError):
    """The request is well-formed but clashes with the stored state (409)."""

    code = "conflict"


class Invalid(Refused, ValueError):
    """The request asks for what cannot be done as things are (422): a cube off the bench, a
    mark the camera does not see, a recording in which the arm did not move. (A malformed file or
    value is a FormatError.)"""

    code = "invalid"


class Forbidden(Refused, PermissionError):
    """The requester's role does not allow this (403): a teacher deciding a model, a viewer
    recording. Nothing is changed."""

    code = "forbidden"


class Unauthenticated(Refused, PermissionError):
    """No valid credentials where they are needed (401): a wrong password, an expired session."""

    code = "unauthenticated"


class Stale(Refused, RuntimeError):
    """The request was made against a version of a row that has changed since (412)."""

    code = "stale"


class RobotFailed(Refused, RuntimeError):
    """The robot is unreachable, failed or did not answer in time (424): the request depended on
    it; not a failure of this server."""

    code = "robot_failed"


class Throttled(Refused, RuntimeError):
    """Too many tries from one client address lately (429); ``retry_after_s`` says when to try again."""

    code = "throttled"

    def __init__(self, message: str, retry_after_s: float) -> None:
        super().__init__(message)
        self.retry_after_s = retry_after_s
