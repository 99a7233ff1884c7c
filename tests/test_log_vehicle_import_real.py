"""``ucfas-mav log import`` on logs written by real autopilots (``tests/data/vehicle_logs/``,
origins and licences in its ``SOURCES.md``): a PX4 ULog, an ArduCopter and an ArduPlane
DataFlash log. Each import is run as a user runs it (the CLI in a process), then checked
against the autopilot's own reader (pyulog, pymavlink's ``DFReader``): record counts per
topic, values read back, the log's clock, the JSON schemas, and ``log validate``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from ucfas_mav.log.reader import open_log
from ucfas_mav.log.tools import validate_log

DATA = Path(__file__).parent / "data" / "vehicle_logs"
ULOG = DATA / "px4_sample_log_small.ulg"
COPTER = DATA / "arducopter_00000081_first_1mb.bin"
PLANE = DATA / "arduplane_test.bin"
TLOG = DATA / "arducopter_dronekit_flight_part.tlog"


def _import(src: Path, out_dir: Path) -> tuple[Path, dict]:
    out = out_dir / (src.stem + ".mcap")
    r = subprocess.run(
        [sys.executable, "-m", "ucfas_mav", "log", "import", str(src), "-o", str(out), "--json"],
        capture_output=True, text=True, timeout=120,
    )
    assert r.returncode == 0, r.stderr
    return out, json.loads(r.stdout)


def _schemas_hold(log, per_topic: int = 5) -> None:
    validators = {
        ch.topic: jsonschema.Draft202012Validator(json.loads(ch.schema_data)) for ch in log.channels
    }
    seen: Counter[str] = Counter()
    for msg in log.iter_messages():
        seen[msg.topic] += 1
        if seen[msg.topic] <= per_topic:
            validators[msg.topic].validate(msg.json())


def _dataflash_messages(path: Path) -> list:
    from pymavlink import DFReader

    reader = DFReader.DFReader_binary(str(path))
    out = []
    while (m := reader.recv_msg()) is not None:
        if m.get_type() not in ("FMT", "FMTU", "UNIT", "MULT"):  # the log's format descriptions
            out.append(m)
    return out


def test_real_px4_ulog_imports_as_pyulog_reads_it(tmp_path: Path) -> None:
    from pyulog import ULog

    ref = ULog(str(ULOG))
    assert ref.msg_info_dict["sys_name"] == "PX4"
    out, body = _import(ULOG, tmp_path)
    assert body["format"] == "ulog" and body["clock"] == "vehicle"
    want = {
        "/px4/" + d.name + (f"/{d.multi_id}" if d.multi_id else ""): len(d.data["timestamp"])
        for d in ref.data_list
    }
    want["/foxglove/log"] = len(ref.logged_messages)
    assert body["topic_counts"] == want
    assert body["record_count"] == sum(want.values()) == 14607
    with open_log(out) as log:
        _schemas_hold(log)
        rates = ref.get_dataset("vehicle_rates_setpoint").data
        rows = [(m.log_time_ns, m.json()) for m in log.iter_messages("/px4/vehicle_rates_setpoint")]
        assert [t for t, _ in rows] == [int(t) * 1000 for t in rates["timestamp"]]
        for axis in ("roll", "pitch", "yaw"):
            assert np.array([r[axis] for _, r in rows], dtype=np.float32).tolist() == rates[axis].tolist()
        assert [r["thrust_body"] for _, r in rows[:3]] == [
            [rates[f"thrust_body[{k}]"][i].item() for k in range(3)] for i in range(3)
        ]
        gyro = ref.get_dataset("vehicle_angular_velocity").data
        xyz = [m.json()["xyz"] for m in log.iter_messages("/px4/vehicle_angular_velocity")]
        assert np.array(xyz, dtype=np.float32).tolist() == np.column_stack(
            [gyro[f"xyz[{k}]"] for k in range(3)]
        ).tolist()
        status = [m.json() for m in log.iter_messages("/px4/vehicle_status")]
        want_arming = ref.get_dataset("vehicle_status").data["arming_state"].tolist()
        assert [s["arming_state"] for s in status] == want_arming
        text = [m.json()["message"] for m in log.iter_messages("/foxglove/log")]
        assert text == [m.message for m in ref.logged_messages] and "Takeoff detected" in text[0]
        assert json.loads(log.metadata["import"]["vehicle_info"])["sys_name"] == "PX4"
    assert validate_log(out).ok


@pytest.mark.parametrize("src", [COPTER, PLANE], ids=["arducopter", "arduplane"])
def test_real_dataflash_imports_as_dfreader_reads_it(src: Path, tmp_path: Path) -> None:
    ref = _dataflash_messages(src)
    out, body = _import(src, tmp_path)
    assert body["format"] == "dataflash" and body["clock"] == "vehicle"
    counts = Counter(m.get_type() for m in ref)
    assert body["record_count"] == len(ref)
    got = {t: n for t, n in body["topic_counts"].items() if t.startswith("/ardupilot/")}
    assert got == {f"/ardupilot/{k}": n for k, n in counts.items()}
    text = [m.Message for m in ref if m.get_type() == "MSG"]
    assert body["topic_counts"]["/foxglove/log"] == len(text)
    with open_log(out) as log:
        _schemas_hold(log)
        imu = [m for m in ref if m.get_type() == "IMU"]
        rows = [(m.log_time_ns, m.json()) for m in log.iter_messages("/ardupilot/IMU")]
        assert len(rows) == len(imu) > 40
        assert [t for t, _ in rows] == [m.TimeUS * 1000 for m in imu]
        for (_, row), m in zip(rows, imu, strict=True):
            assert [row[c] for c in m.fmt.columns] == [getattr(m, c) for c in m.fmt.columns]
        assert [m.json()["message"] for m in log.iter_messages("/foxglove/log")] == text
    assert text[0].startswith("ArduCopter V4.5.7" if src == COPTER else "ArduPlane V3.8.2")
    assert validate_log(out).ok


def test_real_tlog_with_garbage_imports_as_pymavlink_reads_it(tmp_path: Path) -> None:
    from pymavlink import mavutil

    saved = mavutil.mavlink, mavutil.current_dialect  # mavlink_connection sets the process's dialect
    try:
        conn = mavutil.mavlink_connection(str(TLOG))  # pymavlink's ardupilotmega dialect, as the codec's
        ref = []
        bad = 0
        while (m := conn.recv_match()) is not None:
            if m.get_type() == "BAD_DATA":
                bad += 1
            else:
                ref.append(m)
    finally:
        mavutil.mavlink, mavutil.current_dialect = saved
    out, body = _import(TLOG, tmp_path)
    assert body["format"] == "tlog" and body["clock"] == "host"
    assert body["record_count"] == len(ref) == 27600
    assert body["skipped_count"] == bad > 300  # the file's garbage between frames, skipped as pymavlink does
    got = Counter()
    for topic, n in body["topic_counts"].items():
        if topic.startswith(("/mavlink/rx/", "/mavlink/tx/", "/mavlink/sys")):
            got[topic.rsplit("/", 1)[1]] += n
    assert got == Counter(m.get_type() for m in ref)
    vehicle = {t.rsplit("/", 1)[1] for t in body["topic_counts"] if t.startswith("/mavlink/rx/")}
    assert {"HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "SERVO_OUTPUT_RAW"} <= vehicle
    # which side sent a frame, judged from the heartbeats: the vehicle (system 1) rx, the ground
    # station (system 255, HEARTBEAT type GCS) tx, the SiK radio (system 51, no heartbeat) on
    # its own topics, never tx
    by_system = Counter((m.get_srcSystem(), m.get_type()) for m in ref)
    sides = {t: n for t, n in body["topic_counts"].items() if t.startswith(("/mavlink/tx/", "/mavlink/sys"))}
    assert sides == {"/mavlink/tx/HEARTBEAT": by_system[255, "HEARTBEAT"],
                     "/mavlink/tx/REQUEST_DATA_STREAM": by_system[255, "REQUEST_DATA_STREAM"],
                     "/mavlink/sys51/RADIO_STATUS": by_system[51, "RADIO_STATUS"],
                     "/mavlink/sys51/RADIO": by_system[51, "RADIO"]}
    assert by_system[51, "RADIO_STATUS"] > 300
    assert "/mavlink/rx/RADIO_STATUS" not in body["topic_counts"]
    with open_log(out) as log:
        meta = log.metadata["import"]
        assert (meta["vehicle_system"], meta["gcs_systems"], meta["other_systems"]) == ("1", "255", "51")
        raw = Counter((m.json()["dir"], m.json()["sysid"]) for m in log.iter_messages(["/mavlink/raw"]))
        assert set(raw) == {("rx", 1), ("rx", 51), ("tx", 255)}  # every frame byte-exact, as received or sent
        _schemas_hold(log)
        att = [m for m in ref if m.get_type() == "ATTITUDE"]
        rows = [(m.log_time_ns, m.json()) for m in log.iter_messages("/mavlink/rx/ATTITUDE")]
        assert [t for t, _ in rows] == [round(m._timestamp * 1e6) * 1000 for m in att]
        assert [r["roll"] for _, r in rows] == [m.roll for m in att]
    assert validate_log(out).ok

