"""Which addresses the server's robot link may reach (``TEACHBENCH_ROBOT_ADDRESSES``).

The link connects from the server's own network, so an address a client names is checked the way
a firewall would: the host is resolved once, the address it resolved to is checked against the
list, and the link connects to that address (a name that resolves elsewhere a second later, DNS
rebinding, reaches nothing new). A host written in a numeric form other than the canonical one
(``0x7f000001``, ``127.1``, ``017.0.0.1``) is refused: it is how a check by name is slipped past.

An entry is a host, an address or a network, with the ports it allows after a colon:
``192.168.1.0/24``, ``pepper.local:9559``, ``[fe80::1]:9503``, ``10.0.0.7:9559,9503``,
``127.0.0.1:*`` (any port). Without ports, NAOqi's: 9559 (2.5) and 9503 (2.9). Host names in the
list are resolved when it is read.
"""

from __future__ import annotations

import ipaddress
import re
import socket
from dataclasses import dataclass

NAOQI_PORTS = frozenset({9559, 9503})
_NUMERIC_LOOKING = re.compile(r"(0x[0-9a-f]*|[0-9]+)(\.(0x[0-9a-f]*|[0-9]+))*\.?", re.IGNORECASE)

Network = ipaddress.IPv4Network | ipaddress.IPv6Network
Address = ipaddress.IPv4Address | ipaddress.IPv6Address


@dataclass(frozen=True)
class AllowedAddresses:
    entries: tuple[tuple[Network, frozenset[int] | None], ...]  # (network, ports; None: any port)

    def allows(self, address: Address, port: int) -> bool:
        if isinstance(address, ipaddress.IPv6Address) and address.ipv4_mapped is not None:
            address = address.ipv4_mapped  # ::ffff:127.0.0.1 is 127.0.0.1
        return any(
            address in network and (ports is None or port in ports)
            for network, ports in self.entries
            if network.version == address.version
        )


def _split_entry(entry: str) -> tuple[str, str | None]:
    """``entry`` as (host or network, ports or None)."""
    if entry.startswith("["):
        host, _, rest = entry[1:].partition("]")
        if rest.startswith("/"):  # [fc00::]/7:9559
            bits, _, ports = rest[1:].partition(":")
            return f"{host}/{bits}", ports or None
        return host, rest.removeprefix(":") or None
    if entry.count(":") > 1:  # a bare IPv6 address or network: no ports
        return entry, None
    host, _, ports = entry.partition(":")
    return host, ports or None


def _ports(text: str | None, entry: str) -> frozenset[int] | None:
    if text is None:
        return NAOQI_PORTS
    if text == "*":
        return None
    try:
        ports = frozenset(int(p) for p in text.split(","))
    except ValueError:
        raise ValueError(f"robot address {entry!r}: ports are numbers separated by commas, or *") from None
    if not all(0 < p < 65536 for p in ports):
        raise ValueError(f"robot address {entry!r}: a port is 1 to 65535")
    return ports


def parse_allowed(entries: list[str] | tuple[str, ...]) -> AllowedAddresses:
    """The list, with host names resolved now; ValueError naming an entry that is none of the forms."""
    parsed: list[tuple[Network, frozenset[int] | None]] = []
    for entry in entries:
        host, port_text = _split_entry(entry.strip())
        ports = _ports(port_text, entry)
        try:
            parsed.append((ipaddress.ip_network(host, strict=False), ports))
            continue
        except ValueError:
            pass
        try:
            found = {str(info[4][0]) for info in socket.getaddrinfo(host, None, type=socket.SOCK_STREAM)}
        except (OSError, UnicodeError):
            raise ValueError(f"robot address {entry!r}: {host!r} is no network, address or known host") from None
        parsed.extend((ipaddress.ip_network(address.split("%")[0]), ports) for address in sorted(found))
    return AllowedAddresses(tuple(parsed))


def resolve_allowed(host: str, port: int, allowed: AllowedAddresses) -> Address | None:
    """The one address the link may connect to for ``host``: its first resolution, if the list
    allows it with ``port``; None for a host that does not resolve, resolves only to addresses the
    list does not allow, or is written in a non-canonical numeric form."""
    try:
        return _checked(ipaddress.ip_address(host), port, allowed)
    except ValueError:
        pass
    if _NUMERIC_LOOKING.fullmatch(host):
        return None
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (OSError, UnicodeError):
        return None
    for info in infos:
        try:
            resolved = ipaddress.ip_address(str(info[4][0]).split("%")[0])
        except ValueError:  # a resolver's answer that is no address this check knows: not reached
            continue
        if (address := _checked(resolved, port, allowed)) is not None:
            return address
    return None


def _checked(address: Address, port: int, allowed: AllowedAddresses) -> Address | None:
    return address if allowed.allows(address, port) else None
