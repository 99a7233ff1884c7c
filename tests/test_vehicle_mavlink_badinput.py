"""Bad traffic fired at a running vehicle over UDP: it keeps flying, counts everything, stays finite."""

from __future__ import annotations

import math
import random
import struct

from support.vehicle_process import Lockstep, M, finite


def frame(msg: M.MAVLink_message, seq: int = 0) -> bytes:
    mav = M.MAVLink(None, 255, 190)
    mav.seq = seq
    return msg.pack(mav)


def unknown_frame(msg_id: int = 0xABCDE) -> bytes:
    payload = b"\x01\x02\x03\x04"
    hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 255, 190, msg_id & 0xFFFF, msg_id >> 16)
    return hdr + payload + b"\x00\x00"


def actuator(controls: list[float]) -> M.MAVLink_message:
    return M.MAVLink_set_actuator_control_target_message(0, 0, 1, 1, [*controls, 0.0, 0.0, 0.0, 0.0])


def test_garbage_truncated_bad_crc_unknown_nonfinite_and_out_of_range(vehicle) -> None:
    proc, client = vehicle("--lockstep")
    ls = Lockstep(client)
    ls.start()
    ls.offboard_and_arm()
    ls.run(150, throttle=0.65)  # flying
    rng = random.Random(5)
    good = frame(actuator([0.0, 0.0, 0.0, 0.6]))
    garbage = [
        bytes(rng.choice([b for b in range(256) if b not in (0xFD, 0xFE)]) for _ in range(n))
        for n in (1, 7, 64, 300, 4000)
    ]
    for g in garbage:
        client.raw(g)
    for cut in (1, 5, 11, len(good) - 1):
        client.raw(good[:cut])  # truncated frames
    bad = bytearray(good)
    bad[-1] ^= 0xFF
    client.raw(bytes(bad))  # wrong CRC
    bad2 = bytearray(good)
    bad2[12] ^= 0x40  # payload bit flip: CRC mismatch too
    client.raw(bytes(bad2))
    client.raw(unknown_frame())
    client.raw(unknown_frame(0x7FFF))
    client.raw(b"")  # empty datagram
    n_nonfinite = 0
    for bad_controls in (
        [math.nan, 0, 0, 0.5],
        [0, math.inf, 0, 0.5],
        [0, 0, -math.inf, 0.5],
        [0, 0, 0, math.nan],
    ):
        ls.step(lambda c=bad_controls: client.raw(frame(actuator(c))))
        n_nonfinite += 1
    for q_bad in ([math.nan, 0, 0, 0], [1, 0, 0, 0]):
        msg = M.MAVLink_set_attitude_target_message(0, 1, 1, 128, q_bad, math.nan, 0.0, 0.0, 0.5)
        ls.step(lambda msg=msg: client.raw(frame(msg)))
        n_nonfinite += 1
    for big in ([5.0, -3.0, 0, 2.0], [0, 0, 0, -1.0], [1e30, 0, 0, 0.5]):
        ls.step(lambda c=big: client.raw(frame(actuator(c))))
    # A setpoint followed by garbage in one datagram: the setpoint counts, the garbage too.
    ls.step(lambda: client.raw(good + b"\x00\x11\x22"))
    ack = client.command(M.MAV_CMD_DO_SET_MODE, math.nan, math.inf, 0)
    assert ack.result == M.MAV_RESULT_DENIED
    n_nonfinite += 1
    # Keep flying: every published number finite, the vehicle still answers.
    groups = ls.run(200, throttle=0.6)
    for att, lpn in groups:
        assert finite(att.roll, att.pitch, att.yaw, att.rollspeed, att.pitchspeed, att.yawspeed)
        assert finite(lpn.x, lpn.y, lpn.z, lpn.vx, lpn.vy, lpn.vz)
    assert groups[-1][1].z < -0.5
    assert proc.alive()
    assert proc.stop() == 0
    s = proc.stats()
    c = s["counters"]
    assert c["malformed"] == len(garbage) + 1
    assert c["truncated"] == 4
    assert c["bad_crc"] == 2
    assert c["unknown"] == 2
    assert c["non_finite_refused"] == n_nonfinite
    assert c["clamped"] == 3
    assert s["state_finite"] is True
    assert s["plant_nonfinite_commands"] == 0


def test_random_bytes_never_crash_the_vehicle(vehicle) -> None:
    proc, client = vehicle()
    client.hello()
    rng = random.Random(11)
    template = frame(actuator([0.1, 0.0, 0.0, 0.5]))
    for _ in range(400):
        kind = rng.random()
        if kind < 0.4:
            data = bytes(rng.getrandbits(8) for _ in range(rng.randint(1, 120)))
        elif kind < 0.8:  # mutated valid frames (header, length, payload, CRC)
            b = bytearray(template)
            for _ in range(rng.randint(1, 4)):
                b[rng.randrange(len(b))] = rng.getrandbits(8)
            data = bytes(b)
        else:
            data = b"\xfd" + bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 300)))
        client.raw(data)
    client.heartbeat()
    ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    lpn = client.wait("LOCAL_POSITION_NED")
    assert finite(lpn.x, lpn.y, lpn.z, lpn.vx, lpn.vy, lpn.vz)
    assert proc.stop() == 0
    c = proc.stats()["counters"]
    assert c["malformed"] + c["truncated"] + c["bad_crc"] + c["unknown"] > 300
    assert proc.stats()["state_finite"] is True
