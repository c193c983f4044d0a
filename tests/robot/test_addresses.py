"""Which addresses the robot link may reach (server.robot.addresses)."""

import ipaddress

import pytest

from server.config import DEFAULT_ROBOT_ADDRESSES
from server.robot.addresses import parse_allowed, resolve_allowed

DEFAULT = parse_allowed(DEFAULT_ROBOT_ADDRESSES)


@pytest.mark.parametrize(
    ("host", "port"),
    [
        ("127.0.0.1", 9559),
        ("192.168.1.20", 9503),
        ("10.1.2.3", 9559),
        ("::1", 9559),
        ("fe80::1", 9503),
        ("localhost", 9559),
    ],
)
def test_by_default_naoqis_ports_on_loopback_and_the_private_ranges_are_reached(host, port):
    assert resolve_allowed(host, port, DEFAULT) is not None


@pytest.mark.parametrize(
    ("host", "port"),
    [
        ("127.0.0.1", 22),  # not NAOqi's port
        ("192.168.1.20", 5432),
        ("8.8.8.8", 9559),  # not a private address
        ("::ffff:8.8.8.8", 9559),  # the same, written as IPv6
        ("0x7f000001", 9559),  # loopback, written so a check by name misses it
        ("127.1", 9559),
        ("017.0.0.1", 9559),
        ("2130706433", 9559),
        ("no-such-host.invalid", 9559),
    ],
)
def test_other_ports_public_addresses_odd_numeric_forms_and_unknown_names_are_not(host, port):
    assert resolve_allowed(host, port, DEFAULT) is None


def test_the_list_takes_hosts_networks_ports_and_any_port():
    allowed = parse_allowed(["10.0.0.7:9559,9503", "[fe80::2]:9503", "192.168.5.0/24:*", "localhost:7000", "::1"])
    assert resolve_allowed("10.0.0.7", 9503, allowed) == ipaddress.ip_address("10.0.0.7")
    assert resolve_allowed("10.0.0.8", 9503, allowed) is None
    assert resolve_allowed("fe80::2", 9503, allowed) and not resolve_allowed("fe80::2", 9559, allowed)
    assert resolve_allowed("192.168.5.77", 12345, allowed) is not None
    assert resolve_allowed("127.0.0.1", 7000, allowed) is not None  # the name was resolved when read
    assert resolve_allowed("::1", 9559, allowed) and not resolve_allowed("::1", 80, allowed)


@pytest.mark.parametrize("entry", ["10.0.0.0/33", "host.invalid", "10.0.0.1:http", "10.0.0.1:70000"])
def test_an_entry_of_no_form_is_refused_naming_it(entry):
    with pytest.raises(ValueError, match="robot address"):
        parse_allowed([entry])
