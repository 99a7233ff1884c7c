"""Which vehicle HEARTBEATs the bridge believes: the sequence-number rule and the hold rule
of :class:`ucfas_mav.flight.plausibility.HeartbeatGate`, and the udpout link's lock onto
the vehicle's address (real UDP sockets)."""

from __future__ import annotations

import itertools
import socket
import time

from support.vehicle_process import M

from ucfas_mav.flight.plausibility import HEARTBEAT_HOLD_S, HeartbeatGate
from ucfas_mav.mavlink.autopilot import Autopilot
from ucfas_mav.mavlink.link import MavLink

OFFBOARD = 6 << 16
LOITER = (4 << 16) | (3 << 24)


def test_the_vehicles_own_heartbeat_is_believed_at_the_next_frame() -> None:
    g = HeartbeatGate()
    assert g.frame(10) == []
    assert g.heartbeat(11, False, OFFBOARD, 0.0) is None  # waits for the next frame
    (hb,) = g.frame(12)
    assert (hb.armed, hb.custom_mode, hb.how) == (False, OFFBOARD, "in sequence")
    # Frames lost around it (up to the window) still confirm it; wrap-around at 255.
    g.frame(250)
    assert g.heartbeat(255, True, LOITER, 0.1) is None
    assert [h.custom_mode for h in g.frame(3)] == [LOITER]
    assert g.out_of_sequence == 0


def test_a_heartbeat_slipped_between_two_frames_of_the_vehicle_is_never_believed() -> None:
    """Whatever number a stranger gives it, a heartbeat between the vehicle's frames g and
    g + 1 would have to take a number the vehicle then uses itself."""
    for g, s in itertools.product(range(0, 256, 7), range(256)):
        gate = HeartbeatGate()
        gate.frame(g)
        assert gate.heartbeat(s, False, 0, 0.0) is None
        assert gate.frame((g + 1) % 256) == []
        assert gate.out_of_sequence == 1


def test_a_fast_spoofer_never_reaches_the_hold_while_the_vehicle_heartbeats() -> None:
    gate = HeartbeatGate()
    seq = itertools.count()
    believed = []
    t = 0.0
    for _ in range(10_000):  # 10 s: vehicle frames at 250 Hz, its heartbeat at 1 Hz, a spoofer at 100 Hz
        t += 0.004
        k = round(t / 0.004)
        believed += gate.frame(next(seq) % 256)
        if k % 250 == 0:
            hb = gate.heartbeat(next(seq) % 256, True, OFFBOARD, t)
            believed += [hb] if hb else []
        if k % 10 == 0:
            hb = gate.heartbeat((k * 37) % 256, False, LOITER, t)
            believed += [hb] if hb else []
    assert believed and all(h.armed and h.custom_mode == OFFBOARD for h in believed)
    assert gate.out_of_sequence >= 990


def test_heartbeats_off_the_telemetry_counter_are_believed_after_the_hold() -> None:
    """A vehicle whose heartbeats do not share its telemetry's counter still ends the
    flight: every heartbeat for the hold showed the change."""
    gate = HeartbeatGate()
    gate.frame(0)
    reports = []
    for i in range(5):
        hb = gate.heartbeat(200, True, LOITER, float(i))
        gate.frame(1)
        reports.append(hb)
    first = next(i for i, r in enumerate(reports) if r is not None)
    assert first == 3 and first >= HEARTBEAT_HOLD_S  # 1 Hz: the fourth, 3 s after the first
    assert reports[first].how == "held" and reports[first].custom_mode == LOITER


def _udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    return s


def test_bridge_udpout_locks_onto_the_vehicle_and_ignores_other_senders() -> None:
    veh = _udp()
    link = MavLink(f"udpout:127.0.0.1:{veh.getsockname()[1]}", heartbeat=True)
    mav = M.MAVLink(None, 1, 1)
    strangers = [_udp() for _ in range(20)]
    try:
        link.send(M.MAVLink_command_long_message(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0))
        time.sleep(0.05)
        _, bridge_addr = veh.recvfrom(65535)
        veh.sendto(mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav), bridge_addr)
        ap = Autopilot(link)
        assert ap.wait_heartbeat(3.0)[:2] == (1, 1)
        assert link.peer_address == veh.getsockname()
        other = M.MAVLink(None, 1, 1)  # posing as the vehicle's ids
        for s in strangers:
            s.sendto(other.heartbeat_encode(2, 12, 0, 0, 3).pack(other), bridge_addr)
        veh.sendto(mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav), bridge_addr)
        time.sleep(0.05)
        got = link.recv(0.2)
        assert sum(m.msgname == "HEARTBEAT" for m in got) == 1
        assert link.counters.rx_foreign == 20
    finally:
        link.close()
        veh.close()
        for s in strangers:
            s.close()

