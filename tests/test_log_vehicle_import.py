"""``ucfas-mav log import``: autopilot logs (MAVLink tlog, PX4 ULog, ArduPilot DataFlash) into MCAP.

Test data:

* tlog: written by pymavlink's own tlog writer (``mavfile.setup_logfile`` and
  ``mavfile.recv_msg``: 8-byte big-endian Unix time [us] before each received frame) while
  a pymavlink client flies the bundled vehicle (lockstep, OFFBOARD, a climb on throttle): an
  outside writer, a real flight of the bundled vehicle, not of a real autopilot. The import
  is checked against pymavlink's own tlog reader (``mavutil.mavlink_connection``) message by
  message.
* ULog: built byte by byte in the test following the format's definition (PX4
  ``docs/en/dev_log/ulog_file_format.md``; NaN, multi-instances, text) and checked against
  pyulog's reading of the same file.
* Real PX4 and ArduPilot logs: ``tests/test_log_vehicle_import_real.py``.
"""

from __future__ import annotations

import json
import math
import struct
import subprocess
import sys
import types
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: N812
from support.vehicle_process import Lockstep

from ucfas_mav.cli import main as ucfas_main
from ucfas_mav.log import schemas
from ucfas_mav.log.reader import open_log
from ucfas_mav.log.tools import validate_log
from ucfas_mav.log.vehicle_import import VehicleLogError, detect_format, import_log


@pytest.fixture(scope="module")
def flight_tlog(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tlog of a short bundled-vehicle flight, written by pymavlink."""
    from support.vehicle_process import Client, VehicleProcess

    path = tmp_path_factory.mktemp("tlog") / "flight.tlog"
    with VehicleProcess("--lockstep") as proc:
        client = Client(proc.remote_port)
        try:
            # pymavlink's tlog writer is in the generic receive routine (mavfile.recv_msg); its UDP
            # link overrides that routine without it, so the generic one is used here.
            client.conn.setup_logfile(str(path))
            client.conn.recv_msg = types.MethodType(mavutil.mavfile.recv_msg, client.conn)
            ls = Lockstep(client)
            ls.start()
            ls.offboard_and_arm()
            _, lpn = ls.run(200, throttle=0.7)[-1]
            assert lpn.z < -0.2  # it flew
            assert client.arm(False, force=True) == M.MAV_RESULT_ACCEPTED
            ls.run(5)
        finally:
            client.conn.logfile.close()
            client.close()
    return path


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ucfas_mav", *args], capture_output=True, text=True, timeout=120
    )


def _pymavlink_messages(path: Path) -> list[object]:
    conn = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    out = []
    while True:
        m = conn.recv_match()
        if m is None:
            break
        if m.get_type() != "BAD_DATA":
            out.append(m)
    conn.close()
    return out


def _check_schemas(log, per_topic: int = 25) -> int:
    """Validate the first messages of every topic against its channel's schema; the count of all."""
    validators = {
        ch.topic: jsonschema.Draft202012Validator(json.loads(ch.schema_data)) for ch in log.channels
    }
    seen: dict[str, int] = {}
    n = 0
    for msg in log.iter_messages():
        k = seen[msg.topic] = seen.get(msg.topic, 0) + 1
        if k <= per_topic:
            validators[msg.topic].validate(msg.json())
        n += 1
    return n


def test_tlog_import_matches_pymavlink_message_by_message(flight_tlog: Path, tmp_path: Path) -> None:
    assert detect_format(flight_tlog) == "tlog"
    out = tmp_path / "flight.mcap"
    report = import_log(flight_tlog, out)
    expected = _pymavlink_messages(flight_tlog)
    assert report.record_count == len(expected) > 1000
    assert report.message_count == 2 * len(expected)  # decoded and raw
    assert report.skipped_count == 0 and report.clock == "host"
    with open_log(out) as log:
        assert log.metadata["import"]["format"] == "tlog"
        assert log.metadata["import"]["vehicle_system"] == "1"
        got = [(m.topic, m.log_time_ns, m.json()) for m in log.iter_messages() if m.topic != "/mavlink/raw"]
        assert _check_schemas(log) == 2 * len(expected)
    by_key = sorted(got, key=lambda g: (g[1], g[0], g[2]["_seq"]))
    ref = sorted(
        (
            (
                f"/mavlink/{'rx' if m.get_srcSystem() == 1 else 'tx'}/{m.get_type()}",
                round(m._timestamp * 1e6) * 1000,
                m,
            )
            for m in expected
        ),
        key=lambda r: (r[1], r[0], r[2].get_seq()),
    )
    assert [(t, ns) for t, ns, _ in by_key] == [(t, ns) for t, ns, _ in ref]
    for (_, _, fields), (_, _, m) in zip(by_key, ref, strict=True):
        for name in m.get_fieldnames():
            want = getattr(m, name)
            if isinstance(want, bytes | str):
                continue  # strings: compared by the codec's own cross-check tests
            want = schemas.json_safe(list(want) if isinstance(want, list | tuple) else want)
            assert fields[name] == want, (m.get_type(), name)
    topics = report.topic_counts
    for name in ("HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "COMMAND_ACK"):
        assert topics[f"/mavlink/rx/{name}"] > 0
    assert validate_log(out).ok


def test_tlog_with_garbage_and_a_cut_tail_keeps_every_whole_frame(flight_tlog: Path, tmp_path: Path) -> None:
    data = flight_tlog.read_bytes()
    whole = import_log(flight_tlog, tmp_path / "whole.mcap").record_count
    damaged = tmp_path / "damaged.tlog"
    cut = len(data) - 7
    middle = len(data) // 2
    # 13 bytes of garbage spliced into the middle of a frame and a tail cut mid-frame.
    damaged.write_bytes(data[:middle] + b"\x00" * 13 + data[middle:cut])
    report = import_log(damaged, tmp_path / "damaged.mcap")
    assert report.skipped_count >= 2
    assert whole - 3 <= report.record_count < whole
    assert validate_log(tmp_path / "damaged.mcap").ok


def test_cli_import_and_errors(flight_tlog: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli.mcap"
    r = run_cli("log", "import", str(flight_tlog), "-o", str(out), "--json")  # a real process
    assert r.returncode == 0, r.stderr
    body = json.loads(r.stdout)
    assert body["format"] == "tlog" and body["record_count"] > 1000 and out.is_file()
    capsys.readouterr()

    def error_of(*argv: str) -> str:
        assert ucfas_main(list(argv)) == 1
        err = capsys.readouterr().err
        assert err.startswith("error: ") and "Traceback" not in err
        return err

    assert "exists" in error_of("log", "import", str(flight_tlog), "-o", str(out))
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"hello, not a log at all" * 10)
    assert "not a PX4 ULog" in error_of("log", "import", str(junk), "-o", str(tmp_path / "junk.mcap"))
    assert not (tmp_path / "junk.mcap").exists() and not (tmp_path / "junk.mcap.part").exists()
    assert "no such file" in error_of("log", "import", str(tmp_path / "missing.ulg"))
    assert ucfas_main(["log", "import", str(flight_tlog), "-o", str(out), "--force"]) == 0
    assert "records as" in capsys.readouterr().out


def test_dataflash_that_is_not_one_is_refused(tmp_path: Path) -> None:
    fake = tmp_path / "00000001.BIN"
    fake.write_bytes(b"\xa3\x95" + b"\x01" * 40)  # a DataFlash head, then nothing DFReader can read
    with pytest.raises(VehicleLogError):
        import_log(fake, tmp_path / "fake.mcap")
    assert not (tmp_path / "fake.mcap").exists()


# --- ULog, built by the format's definition ---------------------------------------------


def _ulog_message(kind: bytes, body: bytes) -> bytes:
    return struct.pack("<HB", len(body), kind[0]) + body


def _write_ulog(path: Path) -> None:
    # PX4's logger leaves out trailing padding (logged_topics.cpp); pyulog expects that.
    fmt = b"vehicle_attitude:uint64_t timestamp;float[4] q;float yawspeed;int16_t n;"
    out = bytearray(b"ULog\x01\x12\x35" + b"\x01" + struct.pack("<Q", 1000))
    out += _ulog_message(b"B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
    out += _ulog_message(b"F", fmt)
    key = b"char[8] sys_name"
    out += _ulog_message(b"I", bytes([len(key)]) + key + b"PX4test\x00")
    out += _ulog_message(b"A", struct.pack("<BH", 0, 7) + b"vehicle_attitude")
    out += _ulog_message(b"A", struct.pack("<BH", 1, 8) + b"vehicle_attitude")
    for i in range(50):
        for msg_id, sign in ((7, 1.0), (8, -1.0)):
            yawspeed = math.nan if i == 3 else sign * 0.01 * i
            body = struct.pack("<HQ4ffh", msg_id, 2000 + 4000 * i, 1.0, 0.0, 0.0, sign * i, yawspeed, -i)
            out += _ulog_message(b"D", body)
        if i == 10:
            out += _ulog_message(b"L", b"4" + struct.pack("<Q", 2000 + 4000 * i) + b"low battery")
    path.write_bytes(bytes(out))


def test_ulog_import_matches_pyulog(tmp_path: Path) -> None:
    from pyulog import ULog

    src = tmp_path / "built.ulg"
    _write_ulog(src)
    assert detect_format(src) == "ulog"
    ref = ULog(str(src))
    report = import_log(src, tmp_path / "built.mcap")
    assert report.clock == "vehicle" and report.record_count == 101
    assert report.topic_counts == {
        "/foxglove/log": 1,
        "/px4/vehicle_attitude": 50,
        "/px4/vehicle_attitude/1": 50,
    }
    with open_log(tmp_path / "built.mcap") as log:
        assert _check_schemas(log) == 101
        for data in ref.data_list:
            topic = "/px4/vehicle_attitude" + ("/1" if data.multi_id else "")
            rows = [(m.log_time_ns, m.json()) for m in log.iter_messages(topic)]
            assert [t for t, _ in rows] == [int(t) * 1000 for t in data.data["timestamp"]]
            for i, (_, row) in enumerate(rows):
                # float32 fields in their shortest float32 form: the same float32 back
                assert np.array(row["q"], dtype=np.float32).tolist() == [
                    data.data[f"q[{k}]"][i].item() for k in range(4)
                ]
                assert row["n"] == int(data.data["n"][i])
                want = data.data["yawspeed"][i]
                if math.isnan(want):
                    assert row["yawspeed"] == "NaN"
                else:
                    assert np.float32(row["yawspeed"]) == want
        (line,) = [m.json() for m in log.iter_messages("/foxglove/log")]
        assert line["message"] == "low battery" and line["level"] == 3  # ULog WARNING
        assert json.loads(log.metadata["import"]["vehicle_info"])["sys_name"] == "PX4test"
    assert validate_log(tmp_path / "built.mcap").ok


def test_tlog_read_for_the_setpoint_join_matches_pymavlink(flight_tlog: Path) -> None:
    """The join's tlog reader (only the frames it needs decoded) against pymavlink's reader."""
    from ucfas_mav.analysis.vehicle_log import read_vehicle_log

    v = read_vehicle_log(flight_tlog)
    want: dict[str, list[tuple]] = {"ATTITUDE_TARGET": [], "ATTITUDE": [], "LOCAL_POSITION_NED": []}
    for m in _pymavlink_messages(flight_tlog):
        if m.get_type() in want and m.get_srcSystem() == 1:
            d = m.to_dict()
            fields = {"ATTITUDE_TARGET": ("body_roll_rate", "body_pitch_rate", "body_yaw_rate", "thrust"),
                      "ATTITUDE": ("rollspeed", "pitchspeed", "yawspeed"),
                      "LOCAL_POSITION_NED": ("x", "y", "z")}[m.get_type()]
            want[m.get_type()].append((d["time_boot_ms"] * 1e-3, *(d[f] for f in fields)))
    target = np.array(want["ATTITUDE_TARGET"])
    assert v.format == "tlog" and len(v.used) == len(target) > 10
    assert np.array_equal(v.used.time_s, target[:, 0]) and np.array_equal(v.used.thrust, target[:, 4])
    assert np.array_equal(v.used.rates_frd_radps, target[:, 1:4])
    att, lpn = np.array(want["ATTITUDE"]), np.array(want["LOCAL_POSITION_NED"])
    assert np.array_equal(v.rate_time_s, att[:, 0]) and np.array_equal(v.rates_frd_radps, att[:, 1:])
    assert np.array_equal(v.position_ned_m, lpn[:, 1:])


def test_tlog_frames_go_to_the_side_their_system_is_judged_by_its_heartbeats(tmp_path: Path) -> None:
    # A tlog does not say which side sent a frame: each system is judged by its heartbeats.
    def mav(sysid: int, compid: int = 1) -> M.MAVLink:
        return M.MAVLink(None, srcSystem=sysid, srcComponent=compid)

    frames = [
        (mav(7), M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                             0, 0, 0, 3)),
        (mav(7), M.MAVLink_attitude_message(1000, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)),
        (mav(7, 191), M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID,
                                                  0, 0, 0, 3)),  # the vehicle's own companion computer
        (mav(200, 190), M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)),
        (mav(200, 190), M.MAVLink_command_long_message(7, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)),
        (mav(255, 0), M.MAVLink_param_request_list_message(7, 1)),  # a ground station without heartbeat
        (mav(51, 68), M.MAVLink_radio_status_message(120, 110, 90, 40, 41, 3, 2)),  # a SiK radio
        (mav(42, 191), M.MAVLink_heartbeat_message(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID,
                                                   0, 0, 0, 3)),  # a companion with a system of its own
        (mav(42, 191), M.MAVLink_named_value_float_message(1000, b"depth", 1.5)),
        (mav(8), M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 0, 0, 0, 3)),
        (mav(8), M.MAVLink_attitude_message(1000, 0.5, 0.5, 0.5, 0.0, 0.0, 0.0)),  # another vehicle
    ]
    path = tmp_path / "systems.tlog"
    with path.open("wb") as f:
        for i, (link, msg) in enumerate(frames):
            f.write(struct.pack(">Q", 1_700_000_000_000_000 + 1000 * i) + msg.pack(link))
    out = tmp_path / "systems.mcap"
    report = import_log(path, out)
    assert report.record_count == len(frames) and report.skipped_count == 0
    with open_log(out) as log:
        topics = {t for t in log.topics if t != "/mavlink/raw"}
        records = [m.json() for m in log.iter_messages(["/mavlink/raw"])]
        raw = [(r["dir"], r["sysid"], r["name"]) for r in records]
        meta = log.metadata["import"]
        attitude = [m.json()["roll"] for m in log.iter_messages(["/mavlink/rx/ATTITUDE"])]
    assert topics == {
        "/mavlink/rx/HEARTBEAT", "/mavlink/rx/ATTITUDE",  # system 7, both components
        "/mavlink/tx/HEARTBEAT", "/mavlink/tx/COMMAND_LONG", "/mavlink/tx/PARAM_REQUEST_LIST",
        "/mavlink/sys51/RADIO_STATUS", "/mavlink/sys42/HEARTBEAT", "/mavlink/sys42/NAMED_VALUE_FLOAT",
        "/mavlink/sys8/HEARTBEAT", "/mavlink/sys8/ATTITUDE",
    }
    assert attitude == [pytest.approx(0.1)]  # the other vehicle's attitude is not the vehicle's
    assert [d for d, sysid, _ in raw if sysid in (200, 255)] == ["tx"] * 3
    assert {d for d, sysid, _ in raw if sysid not in (200, 255)} == {"rx"}
    assert (meta["vehicle_system"], meta["gcs_systems"], meta["other_systems"]) == ("7", "200,255", "8,42,51")
    assert validate_log(out).ok
