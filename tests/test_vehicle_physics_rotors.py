"""Quad-X rotors: wrench from first principles, exact allocation, saturation priorities, motor lag."""

from __future__ import annotations

import math
import random

import pytest

from sim_vehicle.config import VehicleConfig
from sim_vehicle.rotors import (
    ROTOR_POSITIONS_A,
    ROTOR_SPIN,
    SAT_ROLL_PITCH,
    SAT_THRUST,
    SAT_YAW,
    QuadXRotors,
)

CFG = VehicleConfig()


def _wrench_first_principles(cfg: VehicleConfig, f: tuple[float, ...]) -> tuple[float, float, float, float]:
    """Sum of r_i x F_i (F_i = (0, 0, -f_i) FRD) plus spin reaction moments, from the table."""
    a = cfg.arm_length_m / math.sqrt(2.0)
    kappa = cfg.rotor_moment_coeff_nmps2 / cfg.rotor_thrust_coeff_nps2
    T = tx = ty = tz = 0.0
    for (px, py), spin, fi in zip(ROTOR_POSITIONS_A, ROTOR_SPIN, f):
        r = (a * px, a * py, 0.0)
        F = (0.0, 0.0, -fi)
        tx += r[1] * F[2] - r[2] * F[1]
        ty += r[2] * F[0] - r[0] * F[2]
        tz += r[0] * F[1] - r[1] * F[0] + spin * kappa * fi
        T += fi
    return T, tx, ty, tz


def test_px4_quad_x_layout() -> None:
    # PX4 quad_x: 1 front-right CCW, 2 rear-left CCW, 3 front-left CW, 4 rear-right CW.
    assert ROTOR_POSITIONS_A == ((1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0))
    assert ROTOR_SPIN == (1.0, 1.0, -1.0, -1.0)
    r = QuadXRotors(CFG)
    # More thrust on the right rotors (1, 4) rolls left (negative roll torque).
    assert r.wrench((2.0, 1.0, 1.0, 2.0))[1] < 0
    # More thrust on the front rotors (1, 3) pitches nose up (positive pitch torque).
    assert r.wrench((2.0, 1.0, 2.0, 1.0))[2] > 0
    # CCW rotors (1, 2) faster: reaction pushes the body clockwise seen from above = +yaw FRD.
    assert r.wrench((2.0, 2.0, 1.0, 1.0))[3] > 0


def test_wrench_matches_first_principles() -> None:
    r = QuadXRotors(CFG)
    rng = random.Random(3)
    for _ in range(200):
        f = tuple(rng.uniform(0.0, 3.0) for _ in range(4))
        assert r.wrench(f) == pytest.approx(_wrench_first_principles(CFG, f), abs=1e-13)


def test_allocation_round_trip_exact_when_unsaturated() -> None:
    r = QuadXRotors(CFG)
    rng = random.Random(7)
    for _ in range(500):
        T = rng.uniform(3.0, 10.0)
        tau = (rng.uniform(-0.15, 0.15), rng.uniform(-0.15, 0.15), rng.uniform(-0.02, 0.02))
        f = r.allocate(T, *tau)
        assert r.last_saturation == 0
        assert r.wrench(f) == pytest.approx((T, *tau), abs=1e-12)
        # The rotor speeds that realise it, and the produced wrench after a lag-free step.
        out = r.step(0.001, T, *tau)
        assert out == pytest.approx((T, *tau), abs=1e-12)
        assert r.produced() == pytest.approx((T, *tau), abs=1e-9)


def test_thrust_priority_then_roll_pitch_then_yaw() -> None:
    r = QuadXRotors(CFG)
    fmax = CFG.rotor_thrust_max_n
    # Yaw alone too large at hover: thrust and roll/pitch exact, yaw reduced to what fits.
    T = CFG.weight_n
    f = r.allocate(T, 0.2, -0.1, 1.0)
    w = r.wrench(f)
    assert r.last_saturation == SAT_YAW
    assert w[:3] == pytest.approx((T, 0.2, -0.1), abs=1e-12)
    assert 0.0 < w[3] < 1.0
    assert max(f) == pytest.approx(fmax) or min(f) == pytest.approx(0.0, abs=1e-12)
    # Roll/pitch too large: thrust exact, roll/pitch scaled with their ratio kept, no yaw left.
    f = r.allocate(T, 3.0, 1.5, 0.05)
    w = r.wrench(f)
    assert r.last_saturation & SAT_ROLL_PITCH
    assert w[0] == pytest.approx(T, abs=1e-12)
    assert w[1] / w[2] == pytest.approx(2.0, rel=1e-12)
    # |x| + |y| fills the hover margin: tau_x = max_torque * 3 / (3 + 1.5).
    assert w[1] == pytest.approx(CFG.max_torque_nm[0] * 2.0 / 3.0, rel=1e-9)
    assert w[3] == pytest.approx(0.0, abs=1e-12)
    # Thrust beyond the maximum: clamped, and then no room for torque at all.
    f = r.allocate(100.0, 0.1, 0.1, 0.01)
    assert r.last_saturation & SAT_THRUST
    assert f == (fmax, fmax, fmax, fmax)
    # Negative thrust: clamped to the minimum (zero for the ideal vehicle).
    f = r.allocate(-5.0, 0.0, 0.0, 0.0)
    assert r.last_saturation == SAT_THRUST and f == (0.0, 0.0, 0.0, 0.0)


def test_saturated_allocation_stays_in_limits_and_is_best_roll_pitch() -> None:
    cfg = VehicleConfig.profile("realistic")  # non-zero minimum rotor speed
    r = QuadXRotors(cfg)
    rng = random.Random(11)
    fmin, fmax = cfg.rotor_thrust_min_n, cfg.rotor_thrust_max_n
    for _ in range(500):
        T = rng.uniform(-2.0, 20.0)
        tau = (rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-0.5, 0.5))
        f = r.allocate(T, *tau)
        assert all(fmin <= fi <= fmax for fi in f)
        w = r.wrench(f)
        assert w[0] == pytest.approx(min(max(T, 4 * fmin), 4 * fmax), abs=1e-12)
        # Roll/pitch keeps its direction and is only ever shrunk.
        k = w[1] / tau[0]
        assert -1e-12 <= k <= 1.0 + 1e-12
        assert w[2] == pytest.approx(k * tau[1], abs=1e-12)
        assert -1e-12 <= w[3] / tau[2] <= 1.0 + 1e-12
        if r.last_saturation & SAT_ROLL_PITCH:
            # Scaled as little as possible: before yaw is added, a rotor touches a limit.
            f0 = r.allocate(T, tau[0], tau[1], 0.0)
            assert min(f0) == pytest.approx(fmin, abs=1e-12) or max(f0) == pytest.approx(fmax, abs=1e-12)
        elif r.last_saturation & SAT_YAW:
            # Yaw scaled as little as possible: a rotor touches a limit.
            assert min(f) == pytest.approx(fmin, abs=1e-12) or max(f) == pytest.approx(fmax, abs=1e-12)


def test_motor_lag_time_constant() -> None:
    tau = 0.025
    cfg = CFG.with_(motor_time_constant_s=tau)
    r = QuadXRotors(cfg)
    dt = 0.001
    T = CFG.weight_n
    w_cmd = math.sqrt(T / 4 / cfg.rotor_thrust_coeff_nps2)
    speeds = []
    for _ in range(200):
        r.step(dt, T, 0.0, 0.0, 0.0)
        speeds.append(r.rotor_speeds_radps[0])
    # Exact first-order response sampled at the steps: w(k dt) = w_cmd (1 - e^(-k dt / tau)).
    for k in (1, 10, 25, 50, 199):
        assert speeds[k - 1] == pytest.approx(w_cmd * (1.0 - math.exp(-k * dt / tau)), rel=1e-9)
    assert speeds[24] / w_cmd == pytest.approx(1.0 - math.exp(-1.0), rel=1e-9)  # 63 % at tau
    # Produced thrust lags too; it is reported from the actual speeds.
    r.reset()
    out = r.step(dt, T, 0.0, 0.0, 0.0)
    assert out[0] < 0.1 * T
    assert r.produced() == pytest.approx(out, rel=1e-12)


def test_speed_limits_and_non_finite_command() -> None:
    cfg = VehicleConfig.profile("realistic")
    r = QuadXRotors(cfg.with_(motor_time_constant_s=0.0))
    r.step(0.001, 1e6, 0.0, 0.0, 0.0)
    assert r.rotor_speeds_radps == pytest.approx((cfg.rotor_speed_max_radps,) * 4, rel=1e-12)
    r.step(0.001, 0.0, 0.0, 0.0, 0.0)
    assert r.rotor_speeds_radps == pytest.approx((cfg.rotor_speed_min_radps,) * 4, rel=1e-12)
    f = r.allocate(math.nan, 0.0, math.inf, 0.0)
    assert all(math.isfinite(v) for v in f)
    assert f == r.allocate(0.0, 0.0, 0.0, 0.0)
