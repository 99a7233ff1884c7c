"""A wait for an answer ends at a point of the message stream, not of a datagram or a read.

A vehicle may send a COMMAND_ACK alone or in one datagram with the next state (the bundled
vehicle in lockstep does either, depending on whether the command and the next setpoint
reached it in one read), and the bridge may read one datagram or several at once. What the
bridge does after the ACK must not depend on that: the state behind the ACK is handled after
the wait returns, as if it had come later. Real UDP sockets on 127.0.0.1.
"""

from __future__ import annotations

import os
import socket

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

from ucfas_mav.mavlink.autopilot import Autopilot
from ucfas_mav.mavlink.link import MavLink

mavlink = mavutil.mavlink
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM


def _frames(*msgs: object) -> bytes:
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return b"".join(bytes(m.pack(enc)) for m in msgs)  # type: ignore[attr-defined]


def _ack() -> object:
    return mavlink.MAVLink_command_ack_message(ARM, mavlink.MAV_RESULT_ACCEPTED, 0, 0, 0, 0)


def _state(t_ms: int) -> tuple[object, object]:
    return (
        mavlink.MAVLink_attitude_message(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        mavlink.MAVLink_local_position_ned_message(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    )


@pytest.mark.parametrize("one_datagram", [True, False])
def test_state_behind_an_ack_is_handled_after_the_wait(one_datagram: bool) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    link = MavLink(f"udpin:127.0.0.1:{port}")
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        vehicle.bind(("127.0.0.1", 0))
        hb = mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0, mavlink.MAV_STATE_STANDBY, 3
        )
        vehicle.sendto(_frames(hb), ("127.0.0.1", port))
        ap = Autopilot(link)
        assert ap.wait_heartbeat(3.0)[:2] == (1, 1)
        # The answer is already waiting when the command goes out: ACK, then the next state.
        if one_datagram:
            vehicle.sendto(_frames(_ack(), *_state(1212)), ("127.0.0.1", port))
        else:
            vehicle.sendto(_frames(_ack()), ("127.0.0.1", port))
            vehicle.sendto(_frames(*_state(1212)), ("127.0.0.1", port))
        seen: list[list[str]] = []
        req = ap.request(ARM, (1, 0))  # advanced as the bridge's receive loop does
        while not req.poll():
            seen.append([m.msgname for m in ap.pump(req.wait_s(), req.arrived)])
        res = req.result()
        assert res.result == mavlink.MAV_RESULT_ACCEPTED
        assert [n for batch in seen for n in batch] == ["COMMAND_ACK"]
        later = ap.pump(1.0)
        expected = [("ATTITUDE", 1212), ("LOCAL_POSITION_NED", 1212)]
        assert [(m.msgname, m.time_boot_ms) for m in later] == expected
        assert ap.pump(0.05) == []  # each message is returned once
    finally:
        vehicle.close()
        link.close()
