"""Bridge handshake and loop against a small scripted vehicle over real UDP.

``FakeVehicle`` is a tiny pymavlink vehicle in a thread (PX4 heartbeat, PARAM, COMMAND_LONG
with scripted answers, a lockstep rigid body answering each setpoint with ATTITUDE +
LOCAL_POSITION_NED): it lets the tests script refusals the real vehicle never makes
(deny arming, never ACK, reject OFFBOARD) and check the bridge's reaction from the
user's side (exit code, one-line error, log).
"""

from __future__ import annotations

import base64
import json
import math
import os
import socket
import time
from pathlib import Path

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil
from support.fake_vehicle import (
    DENIED,
    FakeVehicle,
    mavlink,
)

from ucfas_mav.cli import main
from ucfas_mav.mavlink.autopilot import (
    Autopilot,
    HandshakeError,
    float32_param,
)
from ucfas_mav.mavlink.link import MavLink
from ucfas_mav.mavlink.signing import SigningKeyError, load_signing_key


@pytest.fixture
def client_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _fly(capsys: pytest.CaptureFixture[str], port: int, *extra: str) -> tuple[int, str, str]:
    code = main(["fly", "--connect", f"udpin:127.0.0.1:{port}", "--heartbeat-timeout", "3", *extra])
    out, err = capsys.readouterr()
    return code, out, err


# --- unit-level -----------------------------------------------------------------------


def test_float32_param_restores_the_written_decimal() -> None:
    import numpy as np

    for v in (0.0019005, 0.0019536, 0.0036894, 9.8, 0.625, 12.25, 0.5):
        assert float32_param(float(np.float32(v))) == v
    assert float32_param(0.0) == 0.0


def test_signing_key_file_forms(tmp_path: Path) -> None:
    raw = bytes(range(32))
    (tmp_path / "raw.key").write_bytes(raw)
    (tmp_path / "hex.key").write_text(raw.hex() + "\n")
    (tmp_path / "bad.key").write_text("not a key")
    assert load_signing_key(tmp_path / "raw.key") == raw
    assert load_signing_key(tmp_path / "hex.key") == raw
    with pytest.raises(SigningKeyError, match="32 raw bytes or 64 hex"):
        load_signing_key(tmp_path / "bad.key")
    with pytest.raises(SigningKeyError, match="cannot read"):
        load_signing_key(tmp_path / "missing.key")


def test_link_taps_every_frame_byte_exact(client_port: int) -> None:
    frames: list[tuple[str, bytes]] = []
    link = MavLink(f"udpin:127.0.0.1:{client_port}", tap=lambda d, raw, t, m: frames.append((d.value, raw)))
    fake = FakeVehicle(client_port)
    try:
        ap = Autopilot(link)
        sysid, compid, hb = ap.wait_heartbeat(3.0)
        assert (sysid, compid) == (1, 1)
        ident = ap.identify(hb)
        assert ident.bundled and ident.name == "bundled"
        params = ap.read_params(("UCF_IXX", "UCF_THR_MAX"))
        assert params == {"UCF_IXX": 0.0019005, "UCF_THR_MAX": 12.25}
        with pytest.raises(HandshakeError, match="did not send parameter NOPE"):
            ap.read_params(("NOPE",), timeout_s=0.1, attempts=2)
    finally:
        fake.close()
        link.close()
    rx = [raw for d, raw in frames if d == "rx"]
    tx = [raw for d, raw in frames if d == "tx"]
    assert rx and tx
    # Every tapped frame re-parses to exactly one message with the same bytes.
    parser = mavutil.mavlink.MAVLink(None)
    for raw in rx + tx:
        msgs = parser.parse_buffer(raw)
        assert msgs is not None and len(msgs) == 1 and bytes(msgs[0].get_msgbuf()) == raw
    kinds = {mavutil.mavlink.MAVLink(None).parse_buffer(raw)[0].get_type() for raw in tx}
    assert {"HEARTBEAT", "COMMAND_LONG", "PARAM_REQUEST_READ"} <= kinds
    hb = next(
        mavutil.mavlink.MAVLink(None).parse_buffer(r)[0]
        for r in tx
        if mavutil.mavlink.MAVLink(None).parse_buffer(r)[0].get_type() == "HEARTBEAT"
    )
    assert hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER
    assert all(raw[0] == 0xFD for raw in tx)  # MAVLink 2


# --- through the CLI ------------------------------------------------------------------


def test_no_heartbeat_is_a_clear_error(capsys: pytest.CaptureFixture[str], client_port: int) -> None:
    code = main(
        ["fly", "--connect", f"udpin:127.0.0.1:{client_port}", "--heartbeat-timeout", "0.3", "--no-record"]
    )
    _, err = capsys.readouterr()
    assert code == 1
    assert err.strip().splitlines()[-1].startswith("error: no heartbeat from a vehicle")
    assert "Traceback" not in err


@pytest.mark.parametrize(
    ("knob", "expected"),
    [
        ("arm_result", "vehicle refused to arm: DENIED"),
        ("offboard_result", "vehicle refused to switch to OFFBOARD: DENIED"),
    ],
)
def test_refusals_end_with_a_clear_message(
    capsys: pytest.CaptureFixture[str], client_port: int, tmp_path: Path, knob: str, expected: str
) -> None:
    fake = FakeVehicle(client_port, **{knob: DENIED}, offboard_needs_stream_s=0.2)
    try:
        code, _, err = _fly(capsys, client_port, "--logs", str(tmp_path), "--duration", "2")
    finally:
        fake.close()
    assert code == 1, err
    assert err.strip().splitlines()[-1].startswith(f"error: {expected}"), err
    assert "Traceback" not in err


@pytest.mark.slow
def test_unanswered_command_gives_up_within_limits(
    capsys: pytest.CaptureFixture[str], client_port: int, tmp_path: Path
) -> None:
    fake = FakeVehicle(client_port, arm_result=None, offboard_needs_stream_s=0.2)
    t0 = time.monotonic()
    try:
        code, _, err = _fly(capsys, client_port, "--logs", str(tmp_path), "--duration", "2")
    finally:
        fake.close()
    assert code == 1
    assert "did not acknowledge 'arm' after 3 attempts" in err
    assert time.monotonic() - t0 < 15
    assert sum(1 for c, p in fake.commands if c == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and p == 1) == 3


@pytest.mark.slow
def test_offboard_is_asked_only_after_streaming_and_retried(
    capsys: pytest.CaptureFixture[str], client_port: int, tmp_path: Path
) -> None:
    """OFFBOARD TEMPORARILY_REJECTED until 2 s of stream: the bridge retries, then flies and lands."""
    fake = FakeVehicle(client_port, offboard_needs_stream_s=2.0)
    try:
        code, out, err = _fly(
            capsys, client_port, "--logs", str(tmp_path), "--duration", "4", "--json", "--trajectory", "hover"
        )
    finally:
        fake.close()
    assert code == 0, err
    res = json.loads(out)
    assert res["steps"] > 0 and res["log"] and Path(res["log"]).exists()
    modes = [c for c, _ in fake.commands if c == mavlink.MAV_CMD_DO_SET_MODE]
    assert len(modes) >= 2  # at least one temporary rejection was retried
    # The first OFFBOARD request came after >= 1 s of streamed setpoints (preflight).
    assert fake.setpoints[0][3] == 0.0
    assert res["position_rms_m"] < 1e-3
    assert not fake.armed  # disarmed at the end
    assert math.isfinite(res["latency_p99_ms"])


@pytest.mark.slow
def test_vehicle_stops_answering_mid_flight(
    capsys: pytest.CaptureFixture[str], client_port: int, tmp_path: Path
) -> None:

    fake = FakeVehicle(client_port, offboard_needs_stream_s=0.2, stop_after_steps=1500)
    t0 = time.monotonic()
    try:
        code, out, err = _fly(
            capsys,
            client_port,
            "--logs",
            str(tmp_path),
            "--duration",
            "20",
            "--json",
            "--trajectory",
            "hover",
            "--stale",
            "0.6",
        )
    finally:
        fake.close()
    assert code == 3, err
    assert "no vehicle state for" in err and "link lost" in err
    res = json.loads(out)
    assert res["fallback_steps"] > 0 and res["log_finished"] is True
    assert time.monotonic() - t0 < 20


@pytest.mark.slow
def test_stale_state_fallback_then_recovery(
    capsys: pytest.CaptureFixture[str], client_port: int, tmp_path: Path
) -> None:
    """The vehicle hangs 1 s mid-flight: hold-level fallback setpoints, then the state comes
    back, the bridge rejoins the plan and the flight completes."""
    fake = FakeVehicle(client_port, offboard_needs_stream_s=0.2, pause_at_step=1200, pause_s=1.0)
    try:
        code, out, err = _fly(
            capsys,
            client_port,
            "--logs",
            str(tmp_path),
            "--duration",
            "3",
            "--json",
            "--trajectory",
            "hover",
            "--stale",
            "0.6",  # the mechanism under test, not the lockstep default
        )
    finally:
        fake.close()
    assert code == 0, err
    res = json.loads(out)
    assert res["fallback_steps"] > 0
    assert "hold-level fallback" in err and "rejoining the plan" in err
    assert not fake.armed


@pytest.mark.slow
def test_a_plan_flown_without_tracking_is_not_a_success(
    capsys: pytest.CaptureFixture[str], client_port: int, tmp_path: Path
) -> None:
    """The vehicle hangs 1 s every 2 s of its time from the takeoff on: each hang ends in a
    rejoin transition, the next hang comes before it ends, so the plan reaches its end and
    the vehicle lands without one tracking sample. That is exit 3, never "flight complete"."""
    fake = FakeVehicle(client_port, offboard_needs_stream_s=0.2, pause_at_step=100, pause_s=1.0,
                       pause_every_steps=500)
    try:
        code, out, err = _fly(
            capsys, client_port, "--logs", str(tmp_path), "--duration", "3", "--json",
            "--trajectory", "hover", "--stale", "0.6",
        )
    finally:
        fake.close()
    res = json.loads(out)
    assert code == 3 and res["ok"] is False, err
    assert res["message"].startswith("flight incomplete: 0 tracking samples"), res["message"]
    assert "flight complete" not in err
    assert not fake.armed


def test_px4_endpoint_needs_config_and_flies_rates_thrust(
    capsys: pytest.CaptureFixture[str], client_port: int, tmp_path: Path
) -> None:
    """A non-bundled PX4: --config is required, thrust-torque is refused, rates-thrust flies."""
    cfg = tmp_path / "vehicle.toml"
    cfg.write_text(
        "mass_kg = 0.625\ngravity_mps2 = 9.8\ninertia_kgm2 = [0.0019005, 0.0019536, 0.0036894]\n"
        "thrust_min_n = 0.0\nthrust_max_n = 12.25\ntorque_max_nm = [0.5, 0.5, 0.5]\n"
    )
    fake = FakeVehicle(client_port, bundled=False, offboard_needs_stream_s=0.2, px4_rate_loop=True)
    try:
        code, _, err = _fly(capsys, client_port, "--no-record")
        assert code == 2 and "--config FILE.toml" in err and "px4" in err
        code, _, err = _fly(
            capsys, client_port, "--no-record", "--config", str(cfg), "--output-mode", "thrust-torque"
        )
        assert code == 2 and "PX4 v1.14 and later" in err and "use --output-mode rates-thrust" in err
        code, out, err = _fly(
            capsys,
            client_port,
            "--no-record",
            "--config",
            str(cfg),
            "--json",
            "--autopilot",
            "px4",
            "--trajectory",
            "hover",
            "--duration",
            "1",
            "--settle",
            "0.5",
        )
    finally:
        fake.close()
    assert code == 0, err
    res = json.loads(out)
    assert res["position_rms_m"] < 2e-2
    assert fake.setpoints and all(len(sp) == 4 and 0.0 <= sp[3] <= 1.0 for sp in fake.setpoints)


def test_autopilot_flag_is_checked_against_the_heartbeat(
    capsys: pytest.CaptureFixture[str], client_port: int
) -> None:
    fake = FakeVehicle(client_port, bundled=False)
    try:
        code, _, err = _fly(capsys, client_port, "--no-record", "--autopilot", "ardupilot")
    finally:
        fake.close()
    assert code == 1
    assert err.strip().splitlines()[-1] == (
        "error: --autopilot ardupilot, but the vehicle's heartbeat says px4 (autopilot id 12)"
    )


@pytest.mark.parametrize("writer", ["process", "thread"])
def test_rejected_bytes_are_recorded_byte_exact_and_not_delivered(
    client_port: int, tmp_path: Path, writer: str
) -> None:
    """Over a real UDP socket: a bad-CRC ATTITUDE (the loop's fast decoder), a bad-CRC
    HEARTBEAT (pymavlink's parser) and garbage bytes are counted, go to
    ``/mavlink/rejected`` byte-exact with the parser's reason, never reach the caller and
    never appear as frames; the valid frames around them do. ``analyze`` counts them."""
    import socket

    from ucfas_mav.analysis.run import analyze
    from ucfas_mav.log.format import RunMetadata
    from ucfas_mav.log.reader import open_log
    from ucfas_mav.log.recorder import Recorder
    from ucfas_mav.log.tools import validate_log

    log_path = tmp_path / "rejected.mcap"
    rec = Recorder(log_path, RunMetadata(vehicle="noisy"), writer=writer)
    link = MavLink(f"udpin:127.0.0.1:{client_port}", tap=rec.frame)
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    good_att = bytes(vehicle.attitude_encode(10, 0.1, 0.2, 0.3, 0, 0, 0).pack(vehicle))
    bad_att = bytearray(vehicle.attitude_encode(11, 0.1, 0.2, 0.3, 0, 0, 0).pack(vehicle))
    bad_att[-1] ^= 0x5A
    bad_hb = bytearray(vehicle.heartbeat_encode(2, 12, 0, 0, 4, 3).pack(vehicle))
    bad_hb[-2] ^= 0x01
    garbage = b"hello, not MAVLink"
    good_pos = bytes(vehicle.local_position_ned_encode(12, 1.0, 2.0, -3.0, 0, 0, 0).pack(vehicle))
    datagrams = [good_att, bytes(bad_att), bytes(bad_hb), garbage, good_pos]
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    got: list[str] = []
    try:
        for data in datagrams:
            sock.sendto(data, ("127.0.0.1", client_port))
            got += [m.msgname for m in link.recv(1.0)]
    finally:
        sock.close()
        link.close()
    summary = rec.close()
    assert got == ["ATTITUDE", "LOCAL_POSITION_NED"]
    assert link.counters.rx_bad == 3 and summary.finished
    with open_log(log_path) as log:
        frames = [f.raw for f in log.iter_frames() if f.direction.value == "rx"]  # (tx: its heartbeat)
        rejected = [m.json() for m in log.iter_messages("/mavlink/rejected")]
    assert frames == [good_att, good_pos]
    assert [base64.b64decode(r["bytes_b64"]) for r in rejected] == [bytes(bad_att), bytes(bad_hb), garbage]
    assert [r["dir"] for r in rejected] == ["rx"] * 3
    assert "CRC" in rejected[0]["reason"] and "crc" in rejected[1]["reason"].lower()
    assert (rejected[0]["msgid"], rejected[1]["msgid"], rejected[2]["msgid"]) == (30, 0, 0)
    assert rejected[1]["seq"] == bad_hb[4] and rejected[2]["reason"]
    report = validate_log(log_path)
    assert report.ok, report.describe()
    assert analyze(log_path).messages_rejected == 3
