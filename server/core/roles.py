"""Who is asking, and what their role lets them do.

The roles are ordered: each may do everything the one below it may.
- **viewer**: reads everything.
- **teacher**: records and captures targets, and labels and trims the demos they recorded.
- **reviewer**: labels any demo, accepts and rejects demos, decides models and runs jobs.
- **admin**: accounts and roles, deletes, settings and the robot link's allowed addresses.

With no account in the database, the server is one person's tool. A request without credentials
is the local user, with every right (or only a viewer's while ``TEACHBENCH_TOKEN`` guards writes).
The bootstrap token acts as an admin named ``bootstrap``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Literal

from server.core.errors import Forbidden


class Role(IntEnum):
    viewer = 0
    teacher = 1
    reviewer = 2
    admin = 3

    @classmethod
    def named(cls, name: str) -> Role:
        return cls[name]


ROLE_NAMES = tuple(role.name for role in Role)
RoleName = Literal["viewer", "teacher", "reviewer", "admin"]

LOCAL_USER = "local"  # the one user of a server without accounts
BOOTSTRAP_USER = "bootstrap"  # whoever holds TEACHBENCH_TOKEN
EXAMPLE_USER = "example"  # the bundled example data's
RESERVED_NAMES = (LOCAL_USER, BOOTSTRAP_USER, EXAMPLE_USER)

Via = Literal["local", "session", "token", "bootstrap"]


@dataclass(frozen=True)
class Principal:
    """An authenticated requester: their name (what everything they make is attributed to), their
    role, and how they proved it. ``csrf`` is the token a browser session's writes must carry."""

    name: str
    role: Role
    via: Via
    account_id: int | None = None
    session_id: int | None = None
    token_id: int | None = None
    csrf: str | None = None

    def may(self, role: Role) -> bool:
        return self.role >= role


def local_principal(writes_need_token: bool) -> Principal:
    """The requester on a server without accounts, who came without credentials."""
    return Principal(LOCAL_USER, Role.viewer if writes_need_token else Role.admin, "local")


BOOTSTRAP = Principal(BOOTSTRAP_USER, Role.admin, "bootstrap")


def check_owner(by: Principal, owner: str, what: str) -> None:
    """Forbidden unless ``by`` made ``what`` (``owner`` is who did) or reviews: a teacher changes
    only their own demos, recordings and targets."""
    if owner != by.name and not by.may(Role.reviewer):
        whose = f"{owner}'s" if owner else "not yours"
        raise Forbidden(f"{what} is {whose}: a teacher changes only what they recorded (a reviewer, anything)")
