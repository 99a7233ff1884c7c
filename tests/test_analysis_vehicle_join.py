"""The join of the bridge's setpoints with the autopilot's log (``analyze --vehicle-log``):
the matching on synthetic series with a known delay and a known clipping, the readers on a
real PX4 ULog and real ArduPilot logs (``tests/data/vehicle_logs/``) against pyulog, the
imported copy read the same, and the CLI's errors. The end-to-end flight is in
``test_analysis_vehicle_join_e2e.py``."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from ucfas_mav.analysis.vehicle_join import SetpointSeries, held, join_setpoints, response_error
from ucfas_mav.analysis.vehicle_log import VehicleLogReadError, read_vehicle_log
from ucfas_mav.cli import main as ucfas_main
from ucfas_mav.log.vehicle_import import import_log

DATA = Path(__file__).parent / "data"
ULOG = DATA / "vehicle_logs" / "px4_sample_log_small.ulg"
COPTER = DATA / "vehicle_logs" / "arducopter_00000081_first_1mb.bin"
TLOG = DATA / "vehicle_logs" / "arducopter_dronekit_flight_part.tlog"
BRIDGE_THRUST_TORQUE = DATA / "fly_lockstep_hover_host_log_time.mcap"


def _f32(x: np.ndarray) -> np.ndarray:
    return x.astype(np.float32).astype(float)


def test_join_recovers_a_known_delay_and_the_autopilots_clipping() -> None:
    period_s = 0.004
    t = 2.0 + period_s * np.arange(2500)  # 10 s of setpoints, states at 250 Hz
    rates = _f32(np.column_stack([np.sin(t), 0.5 * np.cos(3 * t), 0.1 * np.sin(7 * t)]))
    thrust = _f32(0.4 + 0.05 * np.sin(t))
    sent = SetpointSeries.of(t, rates, thrust)
    # the autopilot reports every 25th setpoint in use, 3 periods after its state, one clipped
    k = np.arange(10, 2490, 25)
    used_rates = rates[k].copy()
    used_rates[7, 0] = 0.25
    used = SetpointSeries.of(t[k] + 3 * period_s, used_rates, thrust[k])
    j = join_setpoints(sent, used)
    unmatched = np.flatnonzero(j.match < 0)
    assert unmatched.tolist() == [7]
    assert np.array_equal(np.delete(j.match, 7), np.delete(k, 7))
    assert np.allclose(j.overlap_latency_s, 3 * period_s, rtol=0, atol=1e-12)
    assert math.isclose(j.median_latency_s, 3 * period_s, abs_tol=1e-12)
    err = j.error_rates_frd_radps
    assert np.abs(np.delete(err, 7, axis=0)).max() == 0.0 and err[7, 0] == 0.25 - rates[k[7], 0]
    assert np.abs(j.error_thrust).max() == 0.0
    d = j.to_dict()
    assert d["matched"] == k.size - 1 and d["unmatched_in_overlap"] == 1
    assert math.isclose(d["latency_ms_p50"], 12.0) and math.isclose(d["latency_ms_max"], 12.0)
    # a vehicle log of another flight: nothing matches, said so
    other = SetpointSeries.of(t[k] + 3 * period_s, used_rates + 0.01, thrust[k])
    assert join_setpoints(sent, other).matched_count == 0


def test_used_setpoint_is_never_one_answering_a_later_state() -> None:
    t = np.array([0.0, 0.004, 0.008])
    rates = np.array([[0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0]])
    sent = SetpointSeries.of(t, rates)
    used = SetpointSeries.of(np.array([0.006]), np.array([[0.3, 0, 0]]))  # the state at 0.008 comes later
    assert join_setpoints(sent, used).match.tolist() == [-1]


def test_response_is_measured_minus_the_setpoint_in_force() -> None:
    used = SetpointSeries.of(np.array([1.0, 2.0]), np.array([[1.0, 0, 0], [2.0, 0, 0]]))
    at = np.array([0.5, 1.0, 1.5, 2.5])
    assert np.isnan(held(used.time_s, used.rates_frd_radps, at)[0]).all()
    err = response_error(used, at, np.full((4, 3), 1.5))
    assert err[1:, 0].tolist() == [0.5, 0.5, -0.5] and err[1:, 1].tolist() == [1.5, 1.5, 1.5]


def test_real_px4_ulog_read_as_pyulog_reads_it_and_its_import_reads_the_same(tmp_path: Path) -> None:
    from pyulog import ULog

    v = read_vehicle_log(ULOG)
    ref = ULog(str(ULOG))
    sp = ref.get_dataset("vehicle_rates_setpoint").data
    assert v.format == "ulog" and v.used_source == "vehicle_rates_setpoint"
    assert np.array_equal(v.used.time_s, sp["timestamp"] * 1e-6)
    assert np.array_equal(v.used.rates_frd_radps, np.column_stack([sp["roll"], sp["pitch"], sp["yaw"]]))
    assert np.array_equal(v.used.thrust, -sp["thrust_body[2]"].astype(float))
    gyro = ref.get_dataset("vehicle_angular_velocity").data
    assert np.array_equal(v.rates_frd_radps, np.column_stack([gyro[f"xyz[{i}]"] for i in range(3)]))
    pos = ref.get_dataset("vehicle_local_position").data
    assert np.array_equal(v.position_ned_m, np.column_stack([pos["x"], pos["y"], pos["z"]]))
    imported = tmp_path / "imported.mcap"
    import_log(ULOG, imported)
    w = read_vehicle_log(imported)
    assert w.format == "mcap" and w.used_source == "vehicle_rates_setpoint"
    assert np.allclose(v.used.time_s, w.used.time_s, rtol=0, atol=1e-9)  # [us] vs [ns] since boot
    for a, b in ((v.used.rates_frd_radps, w.used.rates_frd_radps), (v.used.thrust, w.used.thrust),
                 (v.rates_frd_radps, w.rates_frd_radps), (v.position_ned_m, w.position_ned_m)):
        assert np.array_equal(a.astype(np.float32), b.astype(np.float32))  # float32 both ways


def test_logs_without_rate_setpoints_are_refused_with_what_is_missing(tmp_path: Path) -> None:
    with pytest.raises(VehicleLogReadError, match=r"no body-rate setpoints .*\(RATE\)"):
        read_vehicle_log(COPTER)  # this ArduCopter log does not log RATE (LOG_BITMASK)
    with pytest.raises(VehicleLogReadError, match=r"no body-rate setpoints .*\(ATTITUDE_TARGET\) in this tl"):
        read_vehicle_log(TLOG)  # a real ArduCopter tlog: the ground station did not stream ATTITUDE_TARGET
    with pytest.raises(VehicleLogReadError, match="the bridge's"):
        read_vehicle_log(BRIDGE_THRUST_TORQUE)
    junk = tmp_path / "junk.tlog.txt"
    junk.write_text("not a log")
    with pytest.raises(VehicleLogReadError, match="not a PX4 ULog"):
        read_vehicle_log(junk)
    with pytest.raises(VehicleLogReadError, match="no such file"):
        read_vehicle_log(tmp_path / "missing.ulg")


def test_cli_vehicle_log_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    def error_of(*argv: str) -> str:
        assert ucfas_main(["analyze", *argv]) == 1
        err = capsys.readouterr().err
        assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err
        return err

    log = str(BRIDGE_THRUST_TORQUE)
    assert "exactly one LOG" in error_of(log, log, "--vehicle-log", str(ULOG))
    assert "no such file" in error_of(log, "--vehicle-log", str(tmp_path / "nope.ulg"))
    # a thrust-torque flight sent no body-rate setpoints: nothing to join, said so
    err = error_of(log, "--vehicle-log", str(ULOG), "--no-plots", "--out", str(tmp_path))
    assert "sent no body-rate setpoints" in err and "rates-thrust" in err
