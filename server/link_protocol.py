"""What the server and its robot-link process say to each other (``server.robot_link``), as
classes: the commands the server sends, the link's replies, and the events it sends on its own.

They cross a socket pair pickled, so they are plain frozen dataclasses. A refusal says what kind
of refusal it is (``RefusalKind``), never an HTTP status: the server raises the matching domain
error and the API maps that to a status, as it does for every other refusal.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from server.core.errors import Conflict, Invalid, NotFound, RobotFailed, Stale
from server.robot.kinematics import Arm
from server.robot.naoqi import RobotLogin

RefusalKind = Literal["conflict", "invalid", "not_found", "stale", "robot_failed"]
ERRORS: dict[RefusalKind, type[Exception]] = {
    "conflict": Conflict,
    "invalid": Invalid,
    "not_found": NotFound,
    "stale": Stale,
    "robot_failed": RobotFailed,
}
# What the server's own API answered, when a bridge call was refused there, as a kind of refusal.
KIND_OF_SERVER_STATUS: dict[int, RefusalKind] = {404: "not_found", 412: "stale", 413: "invalid", 422: "invalid"}


@dataclass(frozen=True)
class Refusal:
    detail: str
    kind: RefusalKind = "conflict"
    code: str | None = None  # which refusal of its kind, for a client to act on

    def error(self) -> Exception:
        """The domain error the server raises for it."""
        return ERRORS[self.kind](self.detail, self.code)


def refusal_of_server_status(detail: str, status: int | None, code: str | None) -> Refusal:
    """A refusal the server's own API gave the bridge (``status``), passed on as the same kind."""
    kind = KIND_OF_SERVER_STATUS.get(status or 0, "conflict")
    return Refusal(detail, kind, code)


# --- the server → the link ----------------------------------------------------------------------


@dataclass(frozen=True)
class Connect:
    url: str
    login: RobotLogin | None = None
    insecure: bool = False
    token: str | None = None  # the API credential the link acts with: its operator's (over the socket, not in ps)


class Command:
    """A command to the link; each is answered by one ``Reply``."""


@dataclass(frozen=True)
class SetTeaching(Command):
    task: str
    tags: list[str]


@dataclass(frozen=True)
class SetCompliance(Command):
    arm: Arm
    compliant: bool


@dataclass(frozen=True)
class StartRecording(Command):
    arm: Arm
    correcting: int | None = None  # the robot run this recording corrects by hand
    practice: bool = False  # a rehearsal: nothing is stored


@dataclass(frozen=True)
class StopRecording(Command):
    pass


@dataclass(frozen=True)
class CaptureTarget(Command):
    arm: Arm
    allow_duplicate: bool = False


@dataclass(frozen=True)
class AddView(Command):
    target_id: int


@dataclass(frozen=True)
class Sight(Command):
    pass


@dataclass(frozen=True)
class Predict(Command):
    pass


@dataclass(frozen=True)
class Run(Command):
    plan: dict[str, Any]


@dataclass(frozen=True)
class StopMotion(Command):
    pass


@dataclass(frozen=True)
class Close(Command):
    pass


@dataclass(frozen=True)
class Call:
    call_id: int
    command: Command


# --- the link → the server ----------------------------------------------------------------------


@dataclass(frozen=True)
class Connected:
    facts: dict[str, Any]
    condition: dict[str, Any]
    joint_names: list[str]


@dataclass(frozen=True)
class Failed:
    refusal: Refusal


@dataclass(frozen=True)
class Reply:
    call_id: int
    result: Any = None
    refusal: Refusal | None = None


@dataclass(frozen=True)
class State:
    """The robot now: every joint, the recording and whether a motion runs; its condition
    (stiffness, battery, awake) every second or so."""

    t: float
    joints: dict[str, float]
    recording: dict[str, Any] | None = None
    motion: bool = False
    condition: dict[str, Any] | None = None


@dataclass(frozen=True)
class Recorded:
    """A recording ended: its summary, or why it could not be finished."""

    summary: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Ran:
    """A motion ended: how, and the trial stored (or why it was not)."""

    result: dict[str, Any]


@dataclass(frozen=True)
class Lost:
    why: str
