"""Free loopback ports and the repository's paths."""

from __future__ import annotations

import socket
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PYTHON = sys.executable


def free_udp_port() -> int:
    """An unused UDP port on 127.0.0.1 (bound then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_tcp_port() -> int:
    """An unused TCP port on 127.0.0.1 (bound then released)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def bound_udp() -> socket.socket:
    """A non-blocking UDP socket bound to a free port on 127.0.0.1."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def drain_udp(s: socket.socket) -> int:
    """Read every datagram waiting on ``s``; how many there were."""
    n = 0
    while True:
        try:
            s.recv(65535)
        except BlockingIOError:
            return n
        n += 1
