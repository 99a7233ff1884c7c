"""The join with an ArduPilot DataFlash log (``analyze BRIDGE.mcap --vehicle-log FILE.bin``):
RATE (desired and measured body rates) and CTUN (throttle) read from logs written by the
format's definition (``support/dataflash.py``), the delay fitted where ArduCopter's rate
target is not the sent setpoint itself, and a bundled-vehicle flight in ArduPilot mode
whose own record is written as the DataFlash log ArduCopter would keep of it."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from support.dataflash import CTUN, RATE, DataFlashWriter
from support.recorded_flight import recorded_flight, run_cli

from ucfas_mav.analysis.vehicle_join import SetpointSeries, fit_lag, join_setpoints
from ucfas_mav.analysis.vehicle_log import VehicleLog, read_vehicle_log
from ucfas_mav.analysis.vehicle_report import VehicleJoinReport, write_vehicle_join
from ucfas_mav.log.reader import open_log
from ucfas_mav.log.vehicle_import import import_log


def _log(rate_rows: list[tuple], ctun_rows: list[tuple], path: Path, *, rate_units: str = RATE[3]) -> Path:
    w = DataFlashWriter()
    w.define((*RATE[:3], rate_units), 11)
    w.define(CTUN, 12)
    for r in rate_rows:
        w.write("RATE", *r)
    for c in ctun_rows:
        w.write("CTUN", *c)
    return w.save(path)


def _rate(t_us: int, des_dps: tuple, meas_dps: tuple, aout: float = 0.5) -> tuple:
    (rd, pd, yd), (r, p, y) = des_dps, meas_dps
    return (t_us, rd, r, 0.0, pd, p, 0.0, yd, y, 0.0, 0.0, 0.0, aout, 0.0)


def _ctun(t_us: int, thi: float, tho: float) -> tuple:
    return (t_us, thi, 0.0, tho, 0.35, 1.0, 1.0, 100, 0.0, 0.0, 0.0, 0, 0)


def test_rate_and_ctun_read_in_their_units_and_the_import_reads_the_same(tmp_path: Path) -> None:
    rows = [_rate(2_000_000 + 2500 * i, (10.0 + i, -5.0, 1.0), (9.0, -4.0 - i, 1.5)) for i in range(40)]
    ctun = [_ctun(2_000_000 + 100_000 * i, 0.4 + 0.01 * i, 0.42) for i in range(2)]
    v = read_vehicle_log(_log(rows, ctun, tmp_path / "a.bin"))
    assert v.format == "dataflash" and v.used_source == "RATE"
    assert np.array_equal(v.used.time_s, (2_000_000 + 2500 * np.arange(40)) * 1e-6)
    assert np.allclose(np.degrees(v.used.rates_frd_radps[:, 0]), 10.0 + np.arange(40), rtol=1e-12)
    assert np.allclose(np.degrees(v.rates_frd_radps[:, 1]), -4.0 - np.arange(40), rtol=1e-12)
    assert np.isnan(v.used.thrust).all()  # the thrust is CTUN's, on its own clock
    assert v.throttle_time_s.tolist() == [2.0, 2.1]
    assert np.allclose(v.throttle_in, [0.4, 0.41], atol=1e-7) and np.allclose(v.throttle_out, 0.42, atol=1e-7)
    # a log whose FMTU says rad/s (unit E) is not converted again
    w = read_vehicle_log(_log(rows, ctun, tmp_path / "b.bin", rate_units="sEE-EE-EE-oo--"))
    assert np.allclose(w.used.rates_frd_radps[:, 0], 10.0 + np.arange(40), rtol=1e-12)
    # its log import reads the same
    imported = import_log(tmp_path / "a.bin", tmp_path / "a.mcap")
    assert imported is not None
    u = read_vehicle_log(tmp_path / "a.mcap")
    assert u.format == "mcap" and u.used_source == "RATE"
    for a, b in ((v.used.time_s, u.used.time_s), (v.used.rates_frd_radps, u.used.rates_frd_radps),
                 (v.rates_frd_radps, u.rates_frd_radps), (v.throttle_in, u.throttle_in)):
        assert np.allclose(a, b, rtol=1e-7, atol=1e-9)


def test_a_shaped_rate_target_is_joined_at_the_fitted_lag(tmp_path: Path) -> None:
    # 10 s of setpoints at 250 Hz; the autopilot's RATE at 400 Hz logs a target that follows
    # them 12 ms late, with a correction term of its own added (ArduCopter's attitude-error
    # term): no value is one that was sent, the lag is found by the fit.
    period_s = 0.004
    t = 2.0 + period_s * np.arange(2500)
    rates = np.column_stack([np.sin(2 * t), 0.5 * np.cos(3 * t), 0.2 * np.sin(5 * t)]).astype(np.float32)
    sent = SetpointSeries.of(t, rates.astype(float))
    tu = 2.1 + 0.0025 * np.arange(3800)
    k = np.searchsorted(t, tu - 0.012 + 1e-9, side="right") - 1
    correction = 0.01 * np.column_stack([np.sin(40 * tu), np.cos(37 * tu), np.sin(29 * tu)])
    used = SetpointSeries.of(tu, rates[k].astype(float) + correction)
    lag, rms = fit_lag(sent, used)
    assert lag == pytest.approx(0.012, abs=1e-9)
    assert rms == pytest.approx(float(np.sqrt(np.mean(correction[tu >= t[0] + 0.5] ** 2))), rel=0.05)
    j = join_setpoints(sent, used)
    assert j.matched_count == 0 and j.shift_source == "fit" and j.fit_lag_s == pytest.approx(0.012)
    inside = j.in_overlap
    assert np.allclose(j.error_rates_frd_radps[inside], correction[inside], atol=1e-12)
    d = j.to_dict()
    assert d["fit_lag_ms"] == pytest.approx(12.0) and d["error_at"] == "fit"
    # the same target logged 30 ms late: the fit follows
    assert fit_lag(sent, SetpointSeries.of(tu + 0.018, used.rates_frd_radps))[0] == pytest.approx(0.030)
    # written out: the JSON says where the errors were taken, the figure draws the target as a line
    vehicle = VehicleLog(path=tmp_path / "x.bin", format="dataflash", used_source="RATE", used=used,
                         rate_time_s=tu, rates_frd_radps=used.rates_frd_radps, position_time_s=np.zeros(0),
                         position_ned_m=np.zeros((0, 3)), throttle_time_s=t[::25],
                         throttle_in=np.full(100, 0.4), throttle_out=np.full(100, 0.41))
    report = VehicleJoinReport(vehicle, j, [0.0, 0.0, 0.0], 1.0, 0.0)
    json_path, png = write_vehicle_join(report, tmp_path)
    assert json.loads(json_path.read_text())["error_at"] == "fit" and png.stat().st_size > 10_000
    assert "fitted lag sent -> used [ms]: 12" in report.describe()


def _rows(log_path: Path, topic: str) -> list[dict]:
    with open_log(log_path) as log:
        return [m.json() for m in log.iter_messages([topic])]


@pytest.mark.slow
def test_bundled_vehicle_flight_in_ardupilot_mode_joined_with_its_dataflash_log(tmp_path: Path) -> None:
    bridge, record = recorded_flight(tmp_path, "--autopilot", "ardupilot", "--param", "GUID_OPTIONS=8",
                                     fly_args=("--autopilot", "ardupilot"))
    # The DataFlash log of the flight: what the vehicle reports using (ATTITUDE_TARGET, its
    # body rates and thrust) as RATE RDes/PDes/YDes [deg/s] and CTUN ThI, with the body rates
    # it measured (ATTITUDE) as RATE R/P/Y, TimeUS its time since boot.
    targets = _rows(record, "/mavlink/tx/ATTITUDE_TARGET")
    attitude = _rows(record, "/mavlink/tx/ATTITUDE")
    assert len(targets) > 80 and attitude
    at_t = np.array([a["time_boot_ms"] for a in attitude], dtype=float)
    rate_rows, ctun_rows = [], []
    for m in targets:
        a = attitude[max(int(np.searchsorted(at_t, m["time_boot_ms"], side="right")) - 1, 0)]
        t_us = int(m["time_boot_ms"]) * 1000
        des = tuple(math.degrees(m[f"body_{n}_rate"]) for n in ("roll", "pitch", "yaw"))
        meas = tuple(math.degrees(a[f"{n}speed"]) for n in ("roll", "pitch", "yaw"))
        rate_rows.append(_rate(t_us, des, meas, m["thrust"]))
        ctun_rows.append(_ctun(t_us, m["thrust"], m["thrust"]))
    dataflash = _log(rate_rows, ctun_rows, tmp_path / "flight.bin")

    out = tmp_path / "report"
    r = run_cli("analyze", str(bridge), "--vehicle-log", str(dataflash), "--out", str(out), "--json",
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    joined = json.loads(r.stdout)["vehicle_log"]
    assert joined == json.loads((out / "vehicle_log.json").read_text())
    assert (out / "vehicle_log.png").is_file()
    assert joined["format"] == "dataflash" and joined["used_source"] == "RATE"
    # lockstep: each setpoint in use one period (4 ms) after its state, to the degree round trip
    assert joined["used_in_overlap"] > 80
    assert joined["matched"] == joined["used_in_overlap"], joined
    assert joined["latency_ms_p50"] == pytest.approx(4.0) == joined["latency_ms_max"]
    assert joined["fit_lag_ms"] == pytest.approx(4.0) and joined["error_at"] == "matched"
    assert max(joined["error_rates_max_radps"]) < 1e-5
    assert joined["throttle_in_minus_sent_rms"] < 1e-6  # ThI is the thrust sent, in float32
    assert max(joined["response_rms_radps"]) < 0.05
