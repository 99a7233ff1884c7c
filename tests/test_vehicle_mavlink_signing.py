"""MAVLink 2 signing: signed traffic accepted, unsigned or wrongly signed refused and counted."""

from __future__ import annotations

import time
from pathlib import Path

from support.vehicle_process import Lockstep, M

KEY = bytes(range(32))
WRONG = bytes(range(1, 33))


def packer(key: bytes | None) -> M.MAVLink:
    mav = M.MAVLink(None, 255, 190)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.timestamp = int((time.time() - 1420070400) * 100_000)
    return mav


def command_frame(mav: M.MAVLink, command: int, *params: float) -> bytes:
    p = [*params, *([0.0] * (7 - len(params)))]
    buf = M.MAVLink_command_long_message(1, 1, command, 0, *p).pack(mav)
    mav.seq = (mav.seq + 1) & 0xFF
    return buf


def actuator_frame(mav: M.MAVLink, throttle: float) -> bytes:
    buf = M.MAVLink_set_actuator_control_target_message(0, 0, 1, 1, [0, 0, 0, throttle, 0, 0, 0, 0]).pack(mav)
    mav.seq = (mav.seq + 1) & 0xFF
    return buf


def test_signing_on_refuses_unsigned_and_wrongly_signed(vehicle, tmp_path: Path) -> None:
    keyfile = tmp_path / "key.bin"
    keyfile.write_bytes(KEY)
    proc, client = vehicle("--lockstep", "--signing-key", str(keyfile), signing_key=KEY)
    hb = client.wait("HEARTBEAT", 10)
    assert hb.get_signed() is True  # the vehicle signs what it sends
    ls = Lockstep(client)
    ls.start()  # signed SET_MESSAGE_INTERVAL accepted
    unsigned, wrong = packer(None), packer(WRONG)
    # Commands: unsigned and wrong-key ones get no ACK.
    client.raw(command_frame(unsigned, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
    client.raw(command_frame(wrong, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
    assert not any(m.get_type() in ("COMMAND_ACK", "AUTOPILOT_VERSION") for m in client.collect(0.3))
    # Setpoints: unsigned and wrong-key ones do not advance lockstep time.
    t0 = ls.t_ms
    for _ in range(3):
        client.raw(actuator_frame(unsigned, 0.5))
        client.raw(actuator_frame(wrong, 0.5))
    assert not any(m.get_type() == "ATTITUDE" and m.time_boot_ms > t0 for m in client.collect(0.3))
    # A replayed signed frame (same timestamp) is refused too.
    signed = packer(KEY)
    frame = actuator_frame(signed, 0.0)
    client.raw(frame)
    client.wait("ATTITUDE", cond=lambda m: m.time_boot_ms == t0 + 4)
    client.raw(frame)
    assert not any(m.get_type() == "ATTITUDE" and m.time_boot_ms > t0 + 4 for m in client.collect(0.3))
    ls.t_ms = t0 + 4
    # Properly signed traffic flies the vehicle: offboard handshake and a climb.
    ls.offboard_and_arm()
    _, lpn = ls.run(100, throttle=0.7)[-1]
    assert lpn.z < -0.1
    # Unprotected messages (parameter reads) are served unsigned.
    read = M.MAVLink_param_request_read_message(1, 1, b"UCF_MASS", -1).pack(unsigned)
    client.raw(read)
    assert client.wait("PARAM_VALUE", cond=lambda m: m.param_id == "UCF_MASS").param_value > 0.6
    assert proc.stop() == 0
    c = proc.stats()["counters"]
    assert c["unsigned_refused"] == 4
    assert c["bad_signature_refused"] == 5


def test_hex_key_file_and_signing_off_accepts_unsigned(vehicle, tmp_path: Path) -> None:
    keyfile = tmp_path / "key.hex"
    keyfile.write_text(KEY.hex() + "\n")
    _, client = vehicle("--signing-key", str(keyfile), signing_key=KEY)
    client.hello()
    assert client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == 0
    proc2, plain = vehicle()
    plain.hello()
    assert plain.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == 0
    assert not plain.wait("HEARTBEAT").get_signed()
    assert proc2.stop() == 0
    assert proc2.stats()["counters"]["unsigned_refused"] == 0
