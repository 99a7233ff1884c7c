"""Which vehicle HEARTBEATs the bridge believes: the sequence-number rule and the hold rule
of :class:`ucfas_mav.mavlink.heartbeat_gate.HeartbeatGate`, and the udpout link's lock onto
the vehicle's address (real UDP sockets)."""

from __future__ import annotations

import itertools
import socket
import time

from support.vehicle_process import M

from ucfas_mav.mavlink.autopilot import Autopilot
from ucfas_mav.mavlink.heartbeat_gate import HEARTBEAT_HOLD_S, HeartbeatGate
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


def test_a_heartbeat_copying_the_number_of_the_vehicles_own_is_never_believed() -> None:
    """Before or after the vehicle's heartbeat g + 1 (between its frames g and g + 2), a
    heartbeat numbered g + 1 showing something else: neither is believed at g + 2."""
    for spoof_first in (True, False):
        gate = HeartbeatGate()
        gate.frame(40)
        order = [(41, False, LOITER), (41, True, OFFBOARD)]
        for seq, armed, mode in order if spoof_first else order[::-1]:
            assert gate.heartbeat(seq, armed, mode, 0.0) is None
        assert gate.frame(42) == []
        assert gate.out_of_sequence == 2
        # the same content twice (a duplicating link) is still believed
        gate.heartbeat(43, True, OFFBOARD, 0.1)
        gate.heartbeat(43, True, OFFBOARD, 0.1)
        assert [h.custom_mode for h in gate.frame(44)] == [OFFBOARD, OFFBOARD]


def test_a_heartbeat_flood_between_two_frames_waits_in_bounded_memory() -> None:
    gate = HeartbeatGate()
    gate.frame(0)
    for i in range(100_000):
        gate.heartbeat(1 + i % 16, False, LOITER, 0.0)
    assert len(gate._pending) == gate.seq_window
    assert gate.out_of_sequence == 100_000 - gate.seq_window
    assert gate.frame(1) == []  # the vehicle's next frame: none of them fits before it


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



def _next(mav: M.MAVLink, msg: M.MAVLink_message) -> bytes:
    """The next frame of ``mav``'s stream (its sequence number, then the counter moved on,
    as ``MAVLink.send`` does)."""
    frame = bytes(msg.pack(mav))
    mav.seq = (mav.seq + 1) % 256
    return frame


def test_the_autopilot_status_follows_only_the_heartbeats_the_gate_believes() -> None:
    """Over real UDP: a vehicle streaming ATTITUDE with a 4 Hz heartbeat (armed, OFFBOARD),
    and a spoofer's heartbeats with the vehicle's ids (disarmed; armed in AUTO.LOITER) at
    20 Hz forwarded from the vehicle's own address, as a router does. For longer than the
    hold the status, and what reads it, never shows the spoofer's; the vehicle's own
    disarm changes it at its next frame."""
    veh = _udp()
    link = MavLink(f"udpout:127.0.0.1:{veh.getsockname()[1]}", heartbeat=True)
    mav = M.MAVLink(None, 1, 1)
    spoofer = M.MAVLink(None, 1, 1)
    armed = M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    lies = [(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, OFFBOARD), (armed, LOITER)]
    changes: list[tuple[bool, int]] = []
    try:
        link.send(M.MAVLink_command_long_message(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0))
        time.sleep(0.05)
        _, bridge_addr = veh.recvfrom(65535)
        veh.sendto(_next(mav, mav.heartbeat_encode(2, 12, armed, OFFBOARD, 4)), bridge_addr)
        ap = Autopilot(link)
        ap.wait_heartbeat(3.0)
        ap.identity = None
        ap.on_heartbeat = lambda st: changes.append((st.armed, st.custom_mode))
        assert (ap.status.armed, ap.status.custom_mode, ap.status.heartbeats) == (True, OFFBOARD, 1)
        start = time.monotonic()
        k = 0
        spoofed = 0
        while time.monotonic() - start < HEARTBEAT_HOLD_S + 0.5:
            veh.sendto(_next(mav, mav.attitude_encode(k, 0, 0, 0, 0, 0, 0)), bridge_addr)
            if k % 25 == 0:
                veh.sendto(_next(mav, mav.heartbeat_encode(2, 12, armed, OFFBOARD, 4)), bridge_addr)
            if k % 5 == 0:
                base, custom = lies[spoofed % 2]
                spoofer.seq = (k * 37) % 256  # whatever numbers it picks
                veh.sendto(spoofer.heartbeat_encode(2, 12, base, custom, 4).pack(spoofer), bridge_addr)
                spoofed += 1
            k += 1
            ap.pump(0.01)
            assert (ap.status.armed, ap.status.custom_mode) == (True, OFFBOARD), k
        while ap.pump(0.05):
            pass
        assert spoofed > 50 and ap.heartbeat_gate.out_of_sequence >= spoofed // 2
        assert changes and set(changes) == {(True, OFFBOARD)}
        assert ap.status.armed and ap.status.heartbeats == 1 + len(changes)
        # The vehicle's own disarm: believed at its next frame, the spoofer showing it armed.
        veh.sendto(_next(mav, mav.heartbeat_encode(2, 12, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, OFFBOARD, 3)),
                   bridge_addr)
        spoofer.seq = mav.seq
        veh.sendto(spoofer.heartbeat_encode(2, 12, armed, OFFBOARD, 4).pack(spoofer), bridge_addr)
        ap.pump(0.2)
        assert ap.status.armed
        veh.sendto(_next(mav, mav.attitude_encode(k, 0, 0, 0, 0, 0, 0)), bridge_addr)
        ap.pump(0.2)
        assert not ap.status.armed and changes[-1] == (False, OFFBOARD)
    finally:
        link.close()
        veh.close()
