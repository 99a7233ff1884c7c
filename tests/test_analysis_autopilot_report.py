"""``ucfas-mav analyze`` of an autopilot log (its ``log import`` MCAP, or the log itself), run
as a user runs it (the CLI in a process) on the real logs in ``tests/data/vehicle_logs/``
(origins and licences in its ``SOURCES.md``). What the report says is checked against the
autopilots' own readers (pyulog, pymavlink) on the same files.
"""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data" / "vehicle_logs"
ULOG = DATA / "px4_sample_log_small.ulg"
COPTER = DATA / "arducopter_00000081_first_1mb.bin"
PLANE = DATA / "arduplane_test.bin"
TLOG = DATA / "arducopter_dronekit_flight_part.tlog"
PNGS = ("timeline", "attitude", "rates", "position", "velocity", "actuators")


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ucfas_mav", *args], capture_output=True, text=True,
                          timeout=240)


def _import(src: Path, tmp_path: Path) -> Path:
    out = tmp_path / f"{src.stem}.mcap"
    r = _cli("log", "import", str(src), "-o", str(out))
    assert r.returncode == 0, r.stderr
    return out


def _analyze_json(log: Path, out: Path, *extra: str) -> dict:
    r = _cli("analyze", str(log), "--json", "--out", str(out), *extra)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d == json.loads((out / "autopilot.json").read_text())
    assert f"report: {out / 'report.html'}" in r.stderr
    return d


def test_imported_px4_ulog_report_matches_pyulog(tmp_path: Path) -> None:
    from pyulog import ULog

    mcap = _import(ULOG, tmp_path)
    out = tmp_path / "report"
    d = _analyze_json(mcap, out)
    assert (d["kind"], d["format"], d["autopilot"], d["clock"]) == ("autopilot_log", "ulog", "PX4", "vehicle")
    for name in PNGS:
        assert (out / f"autopilot_{name}.png").stat().st_size > 10_000
    page = (out / "report.html").read_text()
    assert "Plotly.newPlot" in page and "Not computed" in page and "/px4/vehicle_rates_setpoint" in page

    ulog = ULog(str(ULOG))
    data = {x.name: x.data for x in ulog.data_list if x.multi_id == 0}
    status = data["vehicle_status"]
    t_status = status["timestamp"] * 1e-6
    armed = status["arming_state"] == 2  # ARMING_STATE_ARMED, msg/VehicleStatus.msg
    before = np.r_[False, armed[:-1]]
    starts = t_status[armed & ~before]  # this log starts armed, and is disarmed once
    ends = t_status[~armed & before]
    assert [a for a, _ in d["armed_s"]] == pytest.approx(list(starts), abs=1e-9)
    assert [b for _, b in d["armed_s"]] == pytest.approx(list(ends), abs=1e-9)
    assert len(starts) == len(ends) == 1
    assert {m["mode"] for m in d["modes"]} == {"MANUAL"}  # nav_state 0 throughout

    sp, rate = data["vehicle_rates_setpoint"], data["vehicle_angular_velocity"]
    assert d["series"]["rates_setpoint"]["samples"] == sp["timestamp"].size
    assert d["series"]["actuators"]["labels"][:4] == ["output 1", "output 2", "output 3", "output 4"]
    # measured minus the setpoint in force, while armed, recomputed from pyulog's arrays
    t_sp, t_r = sp["timestamp"] * 1e-6, rate["timestamp"] * 1e-6
    k = np.searchsorted(t_sp, t_r, side="right") - 1
    inside = (k >= 0) & np.any([(t_r >= a) & (t_r <= b) for a, b in zip(starts, ends, strict=True)], axis=0)
    for k_axis, axis in enumerate(("roll", "pitch", "yaw")):
        fr, fs = f"xyz[{k_axis}]", axis
        err = rate[fr][inside].astype(float) - sp[fs][k[inside]].astype(float)
        got = d["estimate_minus_setpoint"]["rates"]["per_axis"][axis]
        assert got["samples"] == err.size > 100
        # rel 1e-6: the import writes a float32 as its shortest decimal, read back as a double
        assert got["rms"] == pytest.approx(math.sqrt(float(np.mean(err * err))), rel=1e-6)
    assert any("no reference trajectory" in t for t in d["not_computed"])


def test_arducopter_dataflash_analysed_directly_with_its_rate_pids(tmp_path: Path) -> None:
    from pymavlink import DFReader

    d = _analyze_json(COPTER, tmp_path / "report", "--no-plots")
    assert not list((tmp_path / "report").glob("*.png"))
    assert (d["format"], d["autopilot"]) == ("dataflash", "ArduPilot")
    assert d["vehicle"].startswith("ArduCopter V4.5.7")
    assert [m["mode"] for m in d["modes"]] == ["ALT_HOLD"]  # MODE ModeNum 2 (ArduCopter/mode.h)
    assert d["arming_known"] is False and d["armed_total_s"] is None
    assert any(t.startswith("arming:") for t in d["not_computed"])
    assert any(t.startswith("attitude setpoint: no ATT") for t in d["not_computed"])
    assert d["series"]["attitude"]["source"].startswith("/ardupilot/XKF1")
    assert d["series"]["rates_setpoint"]["source"] == "/ardupilot/PIDR|PIDP|PIDY Tar"
    assert d["series"]["actuators"]["labels"] == ["servo 1", "servo 2", "servo 3", "servo 4"]

    reader = DFReader.DFReader_binary(str(COPTER), zero_time_base=False)
    tar, act = [], []
    while True:
        try:
            m = reader.recv_match(type=["PIDR"])
        except (ValueError, IndexError, KeyError):
            break
        if m is None:
            break
        tar.append(m.Tar)
        act.append(m.Act)
    assert d["series"]["rates_setpoint"]["samples"] == len(tar) > 100
    err = np.array(act) - np.array(tar)  # PIDR: both at one instant, rad/s
    got = d["estimate_minus_setpoint"]["rates"]["per_axis"]["roll"]
    # the setpoint in force at each Act is the Tar logged with it
    assert got["rms"] == pytest.approx(math.sqrt(float(np.mean(err * err))), rel=1e-6)


def test_arduplane_dataflash_arming_from_stat_and_attitude_setpoint_from_att(tmp_path: Path) -> None:
    d = _analyze_json(_import(PLANE, tmp_path), tmp_path / "report", "--no-plots")
    assert d["vehicle"].startswith("ArduPlane V3.8.2")
    assert {m["mode"] for m in d["modes"]} == {"MODE(0)"}  # no ArduPlane name table: the number
    assert len(d["armed_s"]) == 1 and d["armed_s"][0][0] == pytest.approx(82.190514)
    assert d["series"]["attitude_setpoint"]["source"] == "/ardupilot/ATT DesRoll/DesPitch/DesYaw"
    assert set(d["estimate_minus_setpoint"]) == {"attitude"}
    assert any("body-rate setpoint: no RATE" in t for t in d["not_computed"])


def test_real_tlog_import_and_report_match_pymavlink(tmp_path: Path) -> None:
    from pymavlink import mavutil

    mcap = _import(TLOG, tmp_path)
    d = _analyze_json(mcap, tmp_path / "report", "--no-plots")
    assert (d["format"], d["autopilot"], d["clock"]) == ("tlog", "ArduPilot", "host")
    assert d["series"]["position"]["source"] == "LOCAL_POSITION_NED x/y/z"
    assert d["series"]["actuators"]["source"] == "SERVO_OUTPUT_RAW servo*_raw"
    assert any("no ATTITUDE_TARGET" in t for t in d["not_computed"])

    saved = mavutil.mavlink, mavutil.current_dialect  # mavlink_connection sets the process's dialect
    try:
        conn = mavutil.mavlink_connection(str(TLOG), dialect="common")
        t0 = None
        beats: list[tuple[float, int, bool]] = []
        while (m := conn.recv_match()) is not None:
            if m.get_type() == "BAD_DATA":
                continue
            t0 = m._timestamp if t0 is None else t0
            if m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1:
                beats.append((m._timestamp - t0, m.custom_mode, bool(m.base_mode & 128)))
    finally:
        mavutil.mavlink, mavutil.current_dialect = saved
    arm_on = [t for (t, _, a), (_, _, b) in zip(beats[1:], beats[:-1], strict=True) if a and not b]
    assert [a for a, _ in d["armed_s"]] == pytest.approx(arm_on, abs=2e-6)
    # ArduCopter custom_mode 0 STABILIZE, 5 LOITER, 6 RTL (ArduCopter/mode.h), flown armed
    armed_modes = {m["mode"] for m in d["modes"] if m["armed"]}
    assert armed_modes == {"STABILIZE", "LOITER", "RTL"}
    changes = [b for a, b in itertools.pairwise(beats) if (a[1], a[2]) != (b[1], b[2])]
    assert len(d["modes"]) == len(changes) + 1


def test_bad_inputs_give_one_error_line(tmp_path: Path) -> None:
    junk = tmp_path / "junk.ulg"
    junk.write_bytes(b"ULog\x01\x12\x35" + bytes(40))
    for argv, text in (
        ([str(ULOG), str(COPTER)], "analysed on its own"),
        ([str(ULOG), "--vehicle-log", str(COPTER)], "analysed on its own"),
        ([str(junk), "--out", str(tmp_path / "r")], "no ulog messages could be read"),
    ):
        r = _cli("analyze", *argv)
        assert r.returncode == 1
        assert r.stderr.startswith("error: ") and r.stderr.count("\n") == 1 and text in r.stderr, r.stderr
