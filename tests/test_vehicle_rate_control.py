"""The bundled vehicle's PX4 rate loop: filters, RateControl, allocation, thrust curve vs closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from sim_vehicle import rate_control as rc
from sim_vehicle.config import VehicleConfig

CFG = VehicleConfig()


def _rotors() -> tuple[rc.Rotor, ...]:
    return rc.quad_x_rotors(CFG.arm_length_m, CFG.rotor_thrust_max_n, CFG.yaw_moment_ratio_m)


@pytest.mark.parametrize(("fs", "fc"), [(1000.0, 40.0), (1000.0, 20.0), (400.0, 30.0), (250.0, 100.0)])
def test_lowpass2p_is_the_prewarped_butterworth(fs: float, fc: float) -> None:
    f = rc.LowPassFilter2p(fs, fc)
    b0, b1, b2, a1, a2 = f.coefficients()
    b, a = signal.butter(2, fc / (fs / 2.0))
    assert np.allclose([b0, b1, b2], b, rtol=1e-12, atol=1e-15)
    assert np.allclose([1.0, a1, a2], a, rtol=1e-12, atol=1e-15)
    _, h = signal.freqz([b0, b1, b2], [1.0, a1, a2], worN=[0.0, fc, 0.45 * fs], fs=fs)
    assert abs(h[0]) == pytest.approx(1.0, abs=1e-12)
    assert abs(h[1]) == pytest.approx(1.0 / math.sqrt(2.0), abs=1e-12)  # -3 dB exactly at the cutoff
    # The filter's own recursion is that transfer function.
    x = np.sin(2 * np.pi * 7.0 * np.arange(300) / fs) + 0.3
    y_ref = signal.lfilter([b0, b1, b2], [1.0, a1, a2], x)
    f.set_cutoff(fs, fc)
    assert np.allclose([f.apply(v) for v in x], y_ref, atol=1e-12)


def test_lowpass2p_reset_is_steady_and_invalid_cutoffs_pass_through() -> None:
    f = rc.LowPassFilter2p(1000.0, 40.0)
    assert f.reset(0.7) == pytest.approx(0.7, abs=1e-12)
    assert all(f.apply(0.7) == pytest.approx(0.7, abs=1e-12) for _ in range(20))
    for fc in (0.0, -1.0, 500.0, 800.0):
        g = rc.LowPassFilter2p(1000.0, fc)
        assert not g.enabled and [g.apply(v) for v in (1.0, -2.0, 3.5)] == [1.0, -2.0, 3.5]


def test_yaw_alpha_filter_step_response_is_the_discrete_first_order_lag() -> None:
    dt, fc = 1e-3, 2.0
    al = rc.alpha_filter_gain(dt, fc)
    tau = 1.0 / (2 * math.pi * fc)
    assert al == pytest.approx(dt / (dt + tau), rel=1e-15)
    y = 0.0
    for n in range(1, 400):
        y += al * (1.0 - y)
        assert y == pytest.approx(1.0 - (1.0 - al) ** n, abs=1e-12)
        assert abs(y - (1.0 - math.exp(-n * dt / tau))) < 0.01  # the continuous lag within O(dt / tau)
    assert rc.alpha_filter_gain(dt, 0.0) == 1.0


def test_rate_control_step_matches_the_hand_derived_discrete_pid() -> None:
    p = rc.Px4RateParams(p=(0.15, 0.3, 0.2), i=(0.2, 0.4, 0.1), d=(0.003, 0.0, 0.0), ff=(0.05, 0.0, 0.0),
                         k=(1.0, 2.0, 1.0), int_lim=(0.3, 0.05, 0.3))
    ctl = rc.RateControl(p)
    s, dt = (1.0, 0.5, -0.4), 1e-3
    integ = [0.0, 0.0, 0.0]
    kp = (0.15, 0.6, 0.2)
    ki = (0.2, 0.8, 0.1)
    for _ in range(200):
        u = ctl.update((0.0, 0.0, 0.0), s, (2.0, 0.0, 0.0), dt, landed=False)
        for a in range(3):
            expect = kp[a] * s[a] + integ[a] + p.ff[a] * s[a] - (0.003 * 2.0 if a == 0 else 0.0)
            assert u[a] == pytest.approx(expect, abs=1e-12)
            f = 1.0 - (s[a] / math.radians(400.0)) ** 2
            integ[a] = min(max(integ[a] + f * ki[a] * s[a] * dt, -p.int_lim[a]), p.int_lim[a])
    assert ctl.integral[1] == pytest.approx(0.05)  # clamped at MC_PR_INT_LIM
    # Landed: no integration. Saturated in the error's direction: no further integration.
    before = list(ctl.integral)
    ctl.update((0.0, 0.0, 0.0), s, (0.0, 0.0, 0.0), dt, landed=True)
    assert ctl.integral == before
    ctl.sat_pos = [True, False, False]
    ctl.update((0.0, 0.0, 0.0), s, (0.0, 0.0, 0.0), dt, landed=False)
    assert ctl.integral[0] == before[0] and ctl.integral[2] != before[2]


def test_i_factor_fades_the_integrator_at_large_errors() -> None:
    ctl = rc.RateControl(rc.Px4RateParams())
    ctl.update((0.0, 0.0, 0.0), (math.radians(400.0), 0.0, 0.0), (0.0, 0.0, 0.0), 1e-3, landed=False)
    assert ctl.integral[0] == 0.0  # i_factor 0 at a 400 deg/s error


def test_allocation_inverts_the_effectiveness_and_has_px4s_scale() -> None:
    rotors = _rotors()
    al = rc.ControlAllocator(rotors)
    e = rc.effectiveness_matrix(rotors)
    a = CFG.arm_length_m / math.sqrt(2.0)
    ct = CFG.rotor_thrust_max_n
    assert al.torque_per_unit_nm[0] == pytest.approx(2.0 * math.sqrt(2.0) * a * ct, rel=1e-12)
    assert al.torque_per_unit_nm[1] == pytest.approx(2.0 * math.sqrt(2.0) * a * ct, rel=1e-12)
    assert al.torque_per_unit_nm[2] == pytest.approx(4.0 * CFG.yaw_moment_ratio_m * ct, rel=1e-12)
    rng = np.random.default_rng(3)
    for _ in range(50):
        tq = tuple(rng.uniform(-0.08, 0.08, 3))
        th = float(rng.uniform(0.3, 0.6))
        act = np.array(al.allocate(tq, th))  # type: ignore[arg-type]
        wrench = e @ act
        assert np.allclose(wrench[:3], np.array(tq) * np.array(al.torque_per_unit_nm), atol=1e-12)
        assert wrench[5] == pytest.approx(-4.0 * ct * th, rel=1e-12)
        assert np.allclose(al.unallocated, 0.0, atol=1e-12)
        assert al.saturation_flags() == ([False] * 3, [False] * 3)


def test_allocation_saturation_keeps_outputs_in_range_and_reports_it() -> None:
    al = rc.ControlAllocator(_rotors())
    act = al.allocate((2.0, 0.5, 0.0), 0.5)
    assert all(0.0 <= v <= 1.0 for v in act)
    pos, neg = al.saturation_flags()
    assert pos[0] and not neg[0]
    e = rc.effectiveness_matrix(al.rotors) @ np.array(act)
    assert e[0] > 0.0  # still rolls the commanded way, as much as it can


def test_thrust_curve_inverse_and_the_speed_linear_esc() -> None:
    for fac in (0.0, 0.3, 0.8333, 1.0):
        for r in np.linspace(0.0, 1.0, 11):
            x = rc.thrust_curve_signal(float(r), fac)
            assert 0.0 <= x <= 1.0 + 1e-12
            assert rc.thrust_curve(x, fac) == pytest.approx(r, abs=1e-12)
    wmin, wmax, kf = 100.0, 1100.0, 3e-6
    fac = rc.speed_linear_esc_factor(wmin, wmax)
    fmin, fmax = kf * wmin**2, kf * wmax**2
    for x in np.linspace(0.0, 1.0, 11):
        f = kf * (wmin + x * (wmax - wmin)) ** 2
        assert (f - fmin) / (fmax - fmin) == pytest.approx(rc.thrust_curve(float(x), fac), abs=1e-12)


def test_px4_parameter_names_round_trip() -> None:
    p = rc.Px4RateParams(p=(0.1, 0.2, 0.3), yaw_tq_cutoff_hz=3.0)
    d = p.as_params()
    assert d["MC_PITCHRATE_P"] == 0.2 and d["MC_YAW_TQ_CUTOFF"] == 3.0 and d["MC_RR_INT_LIM"] == 0.3
    assert rc.Px4RateParams.from_params(d) == p
    assert set(d) == set(rc.PARAM_RANGES)
    assert rc.Px4RateParams() == rc.Px4RateParams.from_params({})


def test_ac_pid_matches_the_hand_derived_filtered_pid() -> None:
    dt = 1.0 / 400.0
    prm = rc.ArduCopterRateParams()
    pid = rc.AcPid(0.135, 0.135, 0.0036, 0.05, 0.5, 20.0, 2.5, 20.0, dt)
    at, ae, ad = rc.lowpass_alpha(dt, 20.0), rc.lowpass_alpha(dt, 2.5), rc.lowpass_alpha(dt, 20.0)
    assert at == pytest.approx(dt / (dt + 1.0 / (2 * math.pi * 20.0)), rel=1e-15)
    assert rc.lowpass_alpha(dt, 0.0) == 1.0
    target, err, der, integ = 0.0, 0.0, 0.0, 0.0
    for k in range(300):
        tgt, meas = 0.8, 0.1 * math.sin(0.05 * k)
        u = pid.update_all(tgt, meas, False, dt)
        if k == 0:
            target, err, der = tgt, tgt - meas, 0.0
        else:
            last = err
            target += at * (tgt - target)
            err += ae * ((target - meas) - err)
            der += ad * ((err - last) / dt - der)
        integ = min(max(integ + err * 0.135 * dt, -0.5), 0.5)
        assert u == pytest.approx(0.135 * err + integ + 0.0036 * der, abs=1e-12)
        assert pid.get_ff() == pytest.approx(0.05 * target, abs=1e-12)
    # Limited: the integrator may only shrink.
    before = pid.integrator
    pid.update_all(5.0, 0.0, True, dt)
    assert pid.integrator == before
    assert prm.as_params()["ATC_RAT_YAW_FLTE"] == 2.5 and prm.as_params()["ATC_RAT_RLL_FLTD"] == 20.0
    assert rc.ArduCopterRateParams.from_params(prm.as_params()) == prm


def test_arducopter_mixing_reproduces_unsaturated_inputs_and_limits_saturated_ones() -> None:
    rotors = _rotors()
    loop = rc.ArduCopterRateLoop(rc.ArduCopterRateParams(thst_expo=1.0), rotors, 1000.0)
    e = rc.effectiveness_matrix(rotors)
    a = CFG.arm_length_m / math.sqrt(2.0)
    assert loop.torque_per_unit_nm[0] == pytest.approx(2.0 * a * CFG.rotor_thrust_max_n, rel=1e-12)
    for rpy in ((0.1, -0.05, 0.02), (-0.2, 0.1, -0.1)):
        act = np.array(loop.mix(rpy, 0.45))
        w = e @ act
        assert np.allclose(w[:3], np.array(rpy) * np.array(loop.torque_per_unit_nm), atol=1e-12)
        assert w[5] == pytest.approx(-4.0 * CFG.rotor_thrust_max_n * 0.45, rel=1e-12)
        assert loop.limit == [False, False, False]
    act = loop.mix((3.0, 0.0, 1.0), 0.5)
    assert all(0.0 <= v <= 1.0 for v in act) and loop.limit == [True, True, True]
