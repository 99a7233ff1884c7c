"""What a flood can make the bridge's link hold (real UDP on 127.0.0.1).

One ``recv`` returns at most a socket buffer's worth of bytes (``RECV_MAX_BYTES``) and stops
taking datagrams at ``RECV_MAX_MESSAGES`` messages; the rest is there for the next call,
nothing is lost that the kernel queued. Before the link locks onto a vehicle, MAVLink from
many source ports makes at most ``MAX_UDPIN_CLIENTS`` of them clients, the most recent ones."""

from __future__ import annotations

import socket
import time

from support.ports import bound_udp, drain_udp
from support.vehicle_process import M

from ucfas_mav.mavlink.link import MAX_UDPIN_CLIENTS, RECV_MAX_BYTES, RECV_MAX_MESSAGES, MavLink


def _recv_all(link: MavLink) -> list[list[object]]:
    batches = []
    while got := link.recv(0.2):
        batches.append(got)
    return batches


def test_one_recv_holds_a_bounded_share_of_a_flood() -> None:
    link = MavLink("udpin:127.0.0.1:0", heartbeat=False)
    addr = ("127.0.0.1", link.local_port or 0)
    src = bound_udp()
    src.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 1 << 20)
    link_sock = link._conn.port  # the kernel must queue the whole flood for the test to mean it
    link_sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    mav = M.MAVLink(None, 1, 1)
    try:
        # Many small frames per datagram: the message bound is reached first.
        small = b"".join(mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav) for _ in range(50))
        n_small = 400  # 20,000 messages
        for _ in range(n_small):
            src.sendto(small, addr)
        time.sleep(0.2)
        batches = _recv_all(link)
        assert sum(len(b) for b in batches) == 50 * n_small  # nothing lost
        assert len(batches) > 1 and max(len(b) for b in batches) <= RECV_MAX_MESSAGES + 50
        # Large datagrams: the byte bound is reached first.
        big = b"".join(mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav) for _ in range(3000))  # 63 kB
        n_big = 40
        for _ in range(n_big):
            src.sendto(big, addr)
        time.sleep(0.2)
        batches = _recv_all(link)
        assert sum(len(b) for b in batches) == 3000 * n_big
        per_datagram = len(big)
        assert max(len(b) for b in batches) <= (RECV_MAX_BYTES // per_datagram + 1) * 3000
        assert len(batches) >= n_big * per_datagram // RECV_MAX_BYTES
    finally:
        src.close()
        link.close()


def test_udpin_answers_a_bounded_set_of_senders_before_the_lock() -> None:
    link = MavLink("udpin:127.0.0.1:0", heartbeat=False)
    addr = ("127.0.0.1", link.local_port or 0)
    senders = [bound_udp() for _ in range(5 * MAX_UDPIN_CLIENTS)]
    mav = M.MAVLink(None, 1, 1)
    try:
        for s in senders:
            s.sendto(mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav), addr)
            time.sleep(0.002)  # one after another: "most recent" is well defined
            link.recv(0.05)
        assert len(link._conn.clients) == MAX_UDPIN_CLIENTS
        link.send(M.MAVLink_command_long_message(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0))
        time.sleep(0.05)
        answered = [drain_udp(s) for s in senders]
        assert answered[-MAX_UDPIN_CLIENTS:] == [1] * MAX_UDPIN_CLIENTS  # the most recent senders
        assert sum(answered[:-MAX_UDPIN_CLIENTS]) == 0
    finally:
        for s in senders:
            s.close()
        link.close()
