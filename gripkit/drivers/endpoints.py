"""What a gripper address reaches, whatever its spelling: the rig file and the command line compare these.

`localhost:5020`, `127.1:5020` and `127.0.0.1:5020` are one socket, and `/dev/serial/by-id/usb-FTDI_...` is the
`/dev/ttyUSB0` it links to. Compared as typed, a gripper named one way on the command line missed the rig file
entry naming it the other way, and with it the limits that keep its fingers off the sensors.
"""

from __future__ import annotations

import ipaddress
import os
import socket

Endpoint = tuple[str, str, int]
"""("tcp", IP, port) or ("serial", device, 0)."""


def tcp_endpoints(host: str, port: int) -> frozenset[Endpoint]:
    """Every (IP, port) that `host:port` connects to; a name that does not resolve stands for itself
    (lower case), so two spellings of an unknown host never match by accident."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (OSError, UnicodeError, ValueError):
        return frozenset({("tcp", host.lower().rstrip("."), port)})
    return frozenset(("tcp", _canonical_ip(info[4][0]), port) for info in infos)


def serial_endpoint(port: str) -> frozenset[Endpoint]:
    """The device behind a serial port path, links followed; a pyserial URL (`socket://...`) as written."""
    device = port if "://" in port else os.path.realpath(port)
    return frozenset({("serial", device, 0)})


def _canonical_ip(text: str) -> str:
    """One spelling per IP: an IPv4-mapped IPv6 address as its IPv4 form, IPv6 compressed."""
    try:
        address = ipaddress.ip_address(text.split("%", 1)[0])
    except ValueError:
        return text
    if isinstance(address, ipaddress.IPv6Address) and address.ipv4_mapped is not None:
        return str(address.ipv4_mapped)
    return str(address)
