"""Ground truth: the bundled vehicle's ODOMETRY stream, the true-error metrics of fly, analyze and
bench --mavlink, and that the controller never sees it."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from sim_vehicle import telemetry as tm
from sim_vehicle.config import VehicleConfig
from sim_vehicle.plant import Plant
from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.metrics import tracking_metrics, truth_at
from ucfas_mav.core.types import FlightPhase, StepRecord
from ucfas_mav.flight.bridge import BridgeConfig
from ucfas_mav.flight.session import open_session
from ucfas_mav.mavlink.link import mavlink
from ucfas_mav.reference.trajectories import PaperSpiral

ROOT = Path(__file__).resolve().parents[1]


def test_truth_at_exact_interpolated_and_gaps() -> None:
    tt = np.array([0.0, 0.004, 0.008, 0.2])
    tp = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 3.0], [3.0, 2.0, 1.0], [9.0, 9.0, 9.0]])
    out = truth_at([0.004, 0.006, 0.1, -1.0, 0.3], tt, tp)
    assert out[0].tolist() == [1.0, 2.0, 3.0]  # a step at a truth time gets it exactly
    np.testing.assert_allclose(out[1], [2.0, 2.0, 2.0], rtol=1e-12)
    assert np.isnan(out[2:]).all()  # a gap wider than max_gap_s, and outside the truth's span
    assert np.isnan(truth_at([0.0], [], np.zeros((0, 3)))).all()


def test_tracking_metrics_true_error_over_the_same_window() -> None:
    t = np.arange(0.0, 20.0, 0.5)
    ref = np.zeros((t.size, 3))
    pos = np.full((t.size, 3), 0.1)
    truth = np.zeros((t.size, 3))
    truth[:, 0] = 0.003
    truth[t < 10.0] = 5.0  # before the window: ignored
    truth[-3] = np.nan  # one sample without truth
    m = tracking_metrics(t, pos, ref, np.zeros(t.size), np.zeros(t.size), true_position_ned_m=truth)
    assert m.position_rms_m == pytest.approx(0.1 * math.sqrt(3))
    assert m.true_position_rms_m == pytest.approx(0.003) and m.true_position_max_m == pytest.approx(0.003)
    assert m.true_samples == m.samples - 1
    d = m.to_dict()
    assert d["true_position_rms_m"] == pytest.approx(0.003)
    plain = tracking_metrics(t, pos, ref, np.zeros(t.size), np.zeros(t.size))
    assert plain.true_position_rms_m is None and "true_position_rms_m" not in plain.to_dict()


def test_odometry_carries_the_truth_not_the_published_state() -> None:
    cfg = VehicleConfig.profile("realistic")
    p = Plant(cfg, seed=2)
    p.reset((1.0, -2.0, -3.0), yaw_rad=0.4, velocity_ned_mps=(0.5, 0.2, -0.1))
    p.step(0.001, cfg.weight_n, (0.0, 0.0, 0.0))
    truth, meas = p.state(), p.measured()
    assert truth.position_ned_m != meas.position_ned_m
    snap = tm.TelemetrySnapshot(
        1000, meas.position_ned_m, meas.velocity_ned_mps, meas.specific_force_frd_mps2, meas.quat_frd_to_ned,
        meas.euler_rad, meas.rates_frd_radps, True, 2, (0.5,) * 4, (1.0, 0.0, 0.0, 0.0), (0.0,) * 3, 0.5, 0,
        truth=truth,
    )
    m = tm.build_ground_truth_odometry(snap)
    buf = m.pack(mavlink.MAVLink(None, srcSystem=1, srcComponent=1))
    back = mavlink.MAVLink(None).decode(bytearray(buf))
    assert back.frame_id == mavlink.MAV_FRAME_LOCAL_NED and back.child_frame_id == mavlink.MAV_FRAME_BODY_FRD
    f32 = lambda v: float(np.float32(v))  # noqa: E731
    assert (back.x, back.y, back.z) == tuple(f32(v) for v in truth.position_ned_m)
    assert back.q == pytest.approx(list(truth.quat_frd_to_ned), abs=1e-7)
    # velocity in FRD: rotate back to NED
    w, x, y, z = truth.quat_frd_to_ned
    from ucfas_mav.core.frames import quat_rotate

    assert quat_rotate((w, x, y, z), (back.vx, back.vy, back.vz)) == pytest.approx(truth.velocity_ned_mps,
                                                                                     abs=1e-6)
    assert math.isnan(back.pose_covariance[0]) and back.time_usec == 1000


def _ucfas_mav(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "ucfas_mav", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=300)


def test_fly_and_analyze_report_the_true_error(tmp_path: Path) -> None:
    """Realistic profile: the published state is noisy and the truth differs; analyze of the log
    gives the true error fly printed."""
    r = _ucfas_mav("fly", "--profile", "realistic", "--duration", "12", "--json", "--quiet", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    fly = json.loads(r.stdout)
    assert fly["true_samples"] == fly["track_samples"] > 0
    assert 0.0 < fly["true_position_rms_m"] != fly["position_rms_m"]
    assert fly["true_position_max_m"] >= fly["true_position_rms_m"]
    a = _ucfas_mav("analyze", fly["log"], "--json", cwd=tmp_path)
    assert a.returncode == 0, a.stderr
    tracking = json.loads(a.stdout)
    assert tracking["true_position_rms_m"] == pytest.approx(fly["true_position_rms_m"], rel=1e-12)
    assert tracking["true_position_max_m"] == pytest.approx(fly["true_position_max_m"], rel=1e-12)


def _fly_lockstep(truth_stream: bool, config: Path) -> tuple[list[tuple[float, ...]], object]:
    """One short lockstep flight of the vehicle ``config``; the commands of every TRACK step."""
    commands: list[tuple[float, ...]] = []

    def record(rec: StepRecord) -> None:
        if rec.phase is FlightPhase.TRACK:
            c = rec.output.command
            commands.append((rec.state.time_s, c.thrust_n, *c.torque_frd_nm))

    with open_session(vehicle_args=("--config", str(config), "--quiet")) as fs:
        fs.identify(15.0)
        session = fs.configure(rate_hz=250.0)
        if not truth_stream:
            fs.autopilot.set_message_interval(mavlink.MAVLINK_MSG_ID_ODOMETRY, -1, name="ODOMETRY")
        flight = fs.bridge(UCFASController(session.params), PaperSpiral(duration_s=12.0),
                           BridgeConfig(rate_hz=250.0), record_step=record).run()
    assert flight.exit_code == 0, flight.message
    return commands, flight.metrics


@pytest.mark.slow
def test_the_controller_never_reads_the_truth(tmp_path: Path) -> None:
    """With and without the ground-truth stream: bit-identical commands; only the metrics gain
    the true error. The realistic vehicle (aerodynamics, wind, gusts, motor lag) without sensor
    noise, whose lockstep runs repeat bit for bit."""
    cfg = VehicleConfig.profile("realistic").with_(
        position_noise_std_m=0.0, velocity_noise_std_mps=0.0, attitude_noise_std_rad=0.0,
        rates_noise_std_radps=0.0, accel_noise_std_mps2=0.0)
    path = tmp_path / "vehicle.toml"
    cfg.save_toml(path)
    with_truth, m_with = _fly_lockstep(True, path)
    without, m_without = _fly_lockstep(False, path)
    assert len(with_truth) > 500
    assert with_truth == without
    assert m_with.true_position_rms_m is not None and m_without.true_position_rms_m is None  # type: ignore[attr-defined]
    assert m_with.position_rms_m == m_without.position_rms_m  # type: ignore[attr-defined]
