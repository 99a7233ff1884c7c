"""Who is answered: the bridge's udpin locks onto the vehicle's address at its heartbeat and
ignores every other sender; the vehicle answers its first client and never lets another
address take over while the client streams setpoints (real UDP, real processes)."""

from __future__ import annotations

import time

from support.ports import bound_udp, drain_udp
from support.vehicle_process import M

from ucfas_mav.mavlink.autopilot import Autopilot
from ucfas_mav.mavlink.link import MavLink


def test_bridge_udpin_locks_onto_the_vehicle_and_ignores_other_senders() -> None:
    link = MavLink("udpin:127.0.0.1:0", heartbeat=True)
    addr = ("127.0.0.1", link.local_port or 0)
    veh = bound_udp()
    mav = M.MAVLink(None, 1, 1)
    strangers = [bound_udp() for _ in range(200)]
    try:
        # Before the vehicle: garbage from strangers never makes them clients.
        for s in strangers[:50]:
            s.sendto(b"\x00garbage" * 5, addr)
        veh.sendto(mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav), addr)
        ap = Autopilot(link)
        sysid, compid, _ = ap.wait_heartbeat(3.0)
        assert (sysid, compid) == (1, 1)
        # After the lock: well-formed MAVLink from 200 other ports is ignored and counted.
        other = M.MAVLink(None, 1, 1)  # even posing as the vehicle's ids
        for s in strangers:
            s.sendto(other.heartbeat_encode(2, 12, 0, 0, 3).pack(other), addr)
        veh.sendto(mav.heartbeat_encode(2, 12, 0, 0, 3).pack(mav), addr)
        time.sleep(0.05)
        got = link.recv(0.2)
        assert sum(m.msgname == "HEARTBEAT" for m in got) == 1
        assert link.counters.rx_foreign == 200
        drain_udp(veh)
        link.send(M.MAVLink_command_long_message(1, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0))
        time.sleep(0.05)
        assert drain_udp(veh) >= 1
        assert sum(drain_udp(s) for s in strangers) == 0  # nothing goes to anyone else
    finally:
        link.close()
        veh.close()
        for s in strangers:
            s.close()


def test_vehicle_keeps_its_offboard_client_against_a_stray_ground_station(vehicle) -> None:
    proc, client = vehicle()
    client.hello()
    stray = bound_udp()
    gcs = M.MAVLink(None, 254, 190)
    hb = gcs.heartbeat_encode(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 4).pack(gcs)
    vaddr = ("127.0.0.1", proc.bind_port)
    end = time.monotonic() + 1.0
    client_states = 0
    while time.monotonic() < end:  # the client streams setpoints, the stray GCS heartbeats
        client.actuator(0.0, 0.0, 0.0, 0.0)
        stray.sendto(hb, vaddr)
        client_states += sum(m.get_type() == "ATTITUDE" for m in client.collect(0.02))
    assert client_states > 20
    assert drain_udp(stray) == 0  # never got the telemetry
    # The client stops; after PEER_HOLD_S a new client is answered (a new bridge run).
    time.sleep(1.2)
    stray.sendto(hb, vaddr)
    time.sleep(0.3)
    assert drain_udp(stray) > 0
    assert proc.stop() == 0
    assert proc.stats()["counters"]["foreign_senders"] > 10
