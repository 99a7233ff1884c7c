"""UC-FAS with the disturbance observer in the in-process simulation: constant and ramp forces and
torques rejected, the nominal accuracy unchanged, bounded estimates, and a controller that never
raises and never returns a non-finite command."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from ucfas_mav.control.observer import DisturbanceObserver
from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.types import Limit, ReferenceSample, VehicleState
from ucfas_mav.reference.trajectories import make_trajectory
from ucfas_mav.simulation import Scenario, simulate

P = VehicleParams.paper()
SPIRAL = make_trajectory("spiral", duration_s=20.0)


def _error_after(ctl: UCFASController, scenario: Scenario, t0: float = 10.0) -> tuple[float, float]:
    res = simulate(ctl, SPIRAL, P, duration_s=16.0, scenario=scenario)
    assert not res.divergence
    keep = res.time_s >= t0
    pos = float(np.max(np.linalg.norm(res.position_error_ned_m[keep], axis=1)))
    yaw = float(np.max(np.abs(res.yaw_unwrapped_rad - res.reference_yaw_rad)[keep]))
    return pos, yaw


@pytest.mark.parametrize(
    ("scenario", "dob_bound_m"),
    [
        (Scenario(force_ned_n=(0.3, -0.2, 0.4)), 1e-6),
        (Scenario(torque_frd_nm=(0.005, -0.004, 0.003)), 1e-6),
        # a ramp leaves an O(h) zero-order-hold residual: the estimate is of the interval's start
        (Scenario(force_rate_ned_nps=(0.03, -0.02, 0.04)), 2e-5),
        (Scenario(torque_rate_frd_nmps=(5e-4, -4e-4, 3e-4)), 1e-5),
    ],
    ids=["constant-force", "constant-torque", "ramp-force", "ramp-torque"],
)
def test_forces_and_torques_are_rejected(scenario: Scenario, dob_bound_m: float) -> None:
    plain_pos, plain_yaw = _error_after(UCFASController(P), scenario)
    dob_pos, dob_yaw = _error_after(UCFASController(P, observer=DisturbanceObserver()), scenario)
    assert plain_pos > 0.01  # the disturbance matters to the plain law
    assert dob_pos < dob_bound_m
    assert dob_yaw < 5e-5 and dob_yaw <= plain_yaw + 1e-9


@pytest.mark.slow
def test_nominal_accuracy_unchanged() -> None:
    """The paper's 100 s spiral: plain UC-FAS tracks it to 4.33e-8 m RMS after 10 s (the hold residual)."""
    dob = simulate(UCFASController(P, observer=DisturbanceObserver()), make_trajectory("spiral"), P).metrics()
    assert dob.position_rms_m < 5e-8
    assert abs(dob.position_rms_m - 4.33e-8) < 0.01e-8


def test_estimates_stay_in_their_bands_and_freeze_under_saturation() -> None:
    obs = DisturbanceObserver(max_accel_mps2=0.5, max_jerk_mps3=2.0, max_angular_accel_radps2=1.0)
    # 3 N along north is 4.8 m/s^2 on 0.625 kg: far beyond the 0.5 m/s^2 band
    res = simulate(UCFASController(P, observer=obs), SPIRAL, P, duration_s=6.0,
                   scenario=Scenario(force_ned_n=(3.0, 0.0, 0.0), torque_frd_nm=(0.01, 0.0, 0.0)))
    d = res.diagnostics["disturbance_accel_ned_mps2"]
    assert np.max(np.abs(d)) <= 0.5 and np.isclose(np.max(d[:, 0]), 0.5)
    assert np.max(np.abs(res.diagnostics["disturbance_accel_rate_ned_mps3"])) <= 2.0
    assert np.max(np.abs(res.diagnostics["disturbance_angular_accel_frd_radps2"])) <= 1.0
    # saturation: the estimate of the step after a saturated command equals the one before
    small = P.with_(torque_max_nm=(0.01, 0.01, 0.01))
    ctl = UCFASController(small, observer=DisturbanceObserver())
    res = simulate(ctl, SPIRAL, small, duration_s=3.0,
                   scenario=Scenario(initial_euler_error_rad=(0.3, 0.0, 0.0), force_ned_n=(0.2, 0.0, 0.0)))
    sat = res.saturated
    assert sat[:50].any() and not sat.all()
    est = res.diagnostics["disturbance_accel_ned_mps2"]
    held, dropped, start = [], [], None
    for k in range(1, res.steps):
        start = (start if start is not None else res.time_s[k - 1]) if sat[k - 1] else None
        if start is not None:
            (held if res.time_s[k] - start <= 0.25 + 1e-9 else dropped).append(k)
    assert held and all(np.array_equal(est[k], est[k - 1]) for k in held)
    assert all(not np.any(est[k]) for k in dropped)  # a hold past max_hold_s drops to the plain law
    moved = [k for k in range(1, res.steps) if not sat[k - 1] and k > 1 and not sat[k - 2]]
    assert any(not np.array_equal(est[k], est[k - 1]) for k in moved)


def test_guard_freezes_and_the_loop_recovers() -> None:
    ctl = UCFASController(P, observer=DisturbanceObserver())
    ref = ReferenceSample(0.0, (0.0, 0.0, -2.0))
    zero = (0.0, 0.0, 0.0)

    def at(t: float, vel: tuple = zero, euler: tuple = zero) -> VehicleState:
        return VehicleState(t, (0.0, 0.0, -2.0), vel, euler, zero)

    for k in range(5):
        ctl.compute(at(0.004 * k, vel=(0.1, 0.0, 0.0)), ref)
    d_before = ctl._ost.d[:]
    out = ctl.compute(at(0.02, vel=(math.nan, 0.0, 0.0)), ref)
    assert out.limits & Limit.GUARD_NONFINITE and ctl._ost.d == d_before and ctl._ost.frozen
    assert out.diagnostics.disturbance_accel_ned_mps2 == tuple(d_before[:3])  # held, and reported
    out = ctl.compute(at(0.024, euler=(1.6, 0.0, 0.0)), ref)
    assert out.limits & Limit.GUARD_ATTITUDE and ctl._ost.d == d_before
    out = ctl.compute(at(0.028), ref)
    assert not out.limits and ctl._ost.d == d_before  # restarted at the measurement: estimates held once
    out = ctl.compute(at(0.032), ref)
    assert not out.limits and ctl._ost.d != d_before


_SPECIAL = [math.nan, math.inf, -math.inf, 1e308, -1e308, 0.0, math.pi / 2, -math.pi / 2, math.pi, 1e-300]


def _value(rng: random.Random) -> float:
    return rng.choice(_SPECIAL) if rng.random() < 0.15 else rng.uniform(-3.0, 3.0)


@pytest.mark.parametrize(
    "compensated", [False, pytest.param(True, marks=pytest.mark.slow)], ids=["observer", "observer+lag+delay"]
)
def test_never_raises_never_non_finite(compensated: bool) -> None:
    rng = random.Random(7)
    params = P.with_(thrust_min_n=0.0, thrust_max_n=15.0)
    if compensated:
        params = params.with_(motor_time_constant_s=0.05, command_latency_s=0.012)
    ctl = UCFASController(params, observer=DisturbanceObserver())
    t = 0.0
    for i in range(1500 if compensated else 3000):
        t = t + 0.004 if rng.random() > 0.05 else _value(rng)
        state = VehicleState(t, tuple(_value(rng) for _ in range(3)), tuple(_value(rng) for _ in range(3)),
                             tuple(_value(rng) for _ in range(3)), tuple(_value(rng) for _ in range(3)))
        if i % 3:  # mostly near hover, so the law (not only the guards) runs
            state = VehicleState(t, (0.01 * _value(rng), 0.0, -2.0), (0.1, -0.1, 0.0),
                                 (0.05 * rng.uniform(-1, 1), 0.05 * rng.uniform(-1, 1), rng.uniform(-3, 3)),
                                 (0.1, 0.2, -0.1))
        yaw = _value(rng) if i % 7 == 0 else 0.1
        ref = ReferenceSample(t, (0.0, 0.0, -2.0), (0.1, 0.0, 0.0), yaw_rad=yaw)
        out = ctl.compute(state, ref)
        c = out.command
        assert all(math.isfinite(v) for v in (c.thrust_n, *c.torque_frd_nm))
        assert params.thrust_min_n <= c.thrust_n <= params.thrust_max_n
        assert all(abs(v) <= m for v, m in zip(c.torque_frd_nm, params.torque_max_nm))
        d = out.diagnostics
        estimates = d.disturbance_accel_ned_mps2 + d.disturbance_angular_accel_frd_radps2
        assert all(math.isfinite(v) for v in estimates)
    # not poisoned: closing the loop again (a plant with the lag and delay the controller assumes)
    # brings the vehicle back to hover
    from collections import deque

    from ucfas_mav.core.frames import quat_to_euler_zyx
    from ucfas_mav.core.rigid_body import RigidBody, RigidBodyState

    start = RigidBodyState((0.2, -0.1, -1.8), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    body = RigidBody(P.mass_kg, P.inertia_kgm2, P.gravity_mps2, start)
    h, steps = 0.004, round(params.command_latency_s / 0.004)
    pipe: deque = deque([(P.weight_n, 0.0, 0.0, 0.0)] * steps)
    lag = [P.weight_n, 0.0, 0.0, 0.0]
    a = math.exp(-h / params.motor_time_constant_s) if params.motor_time_constant_s else 0.0
    t0 = 1000.0  # a new time base (the garbage left the clock anywhere)
    for k in range(1000):
        st = body.state
        euler = quat_to_euler_zyx(st.quat_frd_to_ned)
        seen = VehicleState(t0 + k * h, st.position_ned_m, st.velocity_ned_mps, euler, st.rates_frd_radps)
        out = ctl.compute(seen, ReferenceSample(t0 + k * h, (0.0, 0.0, -2.0), yaw_rad=0.1))
        pipe.append((out.command.thrust_n, *out.command.torque_frd_nm))
        u = pipe.popleft()
        lag = [u[i] + (lag[i] - u[i]) * a for i in range(4)]
        body.step(h, lag[0], (lag[1], lag[2], lag[3]))
    assert math.dist(body.state.position_ned_m, (0.0, 0.0, -2.0)) < 0.01
