"""The host clock never steps: a wall clock set back or forward in flight moves no stamp."""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from ucfas_mav.core import clock
from ucfas_mav.mavlink.link import MavLink


def test_host_clock_reads_the_epoch_and_is_monotonic() -> None:
    a = clock.host_time_ns()
    b = time.time_ns()
    c = clock.host_time_ns()
    assert abs(b - a) < 5_000_000_000 and c >= a  # epoch-based, and never back


@pytest.mark.parametrize("step_s", [-10.0, 3.0])
def test_link_receive_stamps_ignore_a_wall_clock_step(monkeypatch: pytest.MonkeyPatch, step_s: float) -> None:
    """Over real UDP: the wall clock jumps by ``step_s`` between two datagrams; the link's
    receive stamps of the two stay a few milliseconds apart."""
    sender = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    real_time_ns = time.time_ns
    with MavLink("udpin:127.0.0.1:0", heartbeat=False) as link:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        stamps = []
        for k in range(2):
            if k == 1:
                monkeypatch.setattr(time, "time_ns", lambda: real_time_ns() + int(step_s * 1e9))
            frame = bytes(sender.attitude_encode(k, 0, 0, 0, 0, 0, 0).pack(sender))
            sock.sendto(frame, ("127.0.0.1", link.local_port))
            got: list = []
            deadline = time.monotonic() + 2.0
            while not got and time.monotonic() < deadline:
                got = link.recv(0.2)
            stamps.append(got[0].rx_ns)
        sock.close()
    assert 0 <= stamps[1] - stamps[0] < 1_000_000_000
