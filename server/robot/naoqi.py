"""How NAOqi is reached: 2.5 on plain ``tcp://IP:9559``; 2.9 (Android Pepper) on
``tcps://IP:9503``, TLS with a self-signed certificate and a user/password login."""

from __future__ import annotations

from dataclasses import dataclass, field
from urllib.parse import urlsplit

ROBOT_PASSWORD_ENV = "TEACHBENCH_ROBOT_PASSWORD"  # NAOqi 2.9's password: never a flag in the process list


@dataclass(frozen=True)
class RobotLogin:
    """NAOqi 2.9's login: a user and password (the robot's account, or what a client offers)."""

    user: str
    password: str = field(repr=False)


def parse_endpoint(url: str) -> tuple[bool, str, int]:
    """``tcp://HOST:PORT`` (NAOqi 2.5) or ``tcps://HOST:PORT`` (2.9) → (secure, host, port);
    ValueError naming the two forms for anything else."""
    try:
        parsed = urlsplit(url)
        port = parsed.port
    except ValueError:  # a port past 65535, a bracketed host that is no IPv6 address
        parsed, port = urlsplit(""), None
    if parsed.scheme not in ("tcp", "tcps") or not parsed.hostname or port is None:
        raise ValueError(f"{url!r} is not a NAOqi endpoint: tcp://HOST:9559 (NAOqi 2.5) or tcps://HOST:9503 (2.9)")
    return parsed.scheme == "tcps", parsed.hostname, port
