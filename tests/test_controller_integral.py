"""Integral action: removes the steady error of a mass mismatch, stays linear, robust time handling."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import scipy.linalg

from ucfas_mav.control.ucfas import IntegralAction, UCFASController
from ucfas_mav.core.frames import euler_zyx_to_quat
from ucfas_mav.core.gains import GainDesignError, UCFASGains, companion_matrix, polynomial_roots
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.rigid_body import RigidBody, RigidBodyState
from ucfas_mav.core.types import Limit, ReferenceSample, VehicleState
from ucfas_mav.reference.trajectories import Helix

P = VehicleParams.paper()  # controller: m = 0.625 kg
PLANT_MASS = 0.6875  # +10 %
REF = ReferenceSample(0.0, (0.5, -0.3, -2.0), yaw_rad=0.4)
HOVER = VehicleState(0.0, (0.0, 0.0, -2.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def _fly(ctrl: UCFASController, ref, seconds: float, dt: float, mass: float, start=(0.0, 0.0, -1.5)):
    rb = RigidBody(
        mass,
        P.inertia_kgm2,
        P.gravity_mps2,
        RigidBodyState(start, (0.0, 0.0, 0.0), euler_zyx_to_quat(0.0, 0.0, 0.2), (0.0, 0.0, 0.0)),
    )
    log = []
    for k in range(round(seconds / dt) + 1):
        t = k * dt
        st = rb.state
        s = st.vehicle_state(t)
        r = ref(t)
        out = ctrl.compute(s, r)
        log.append((t, s, r, out))
        rb.step(dt, out.command.thrust_n, out.command.torque_frd_nm)
    return log


def _hover(t: float) -> ReferenceSample:
    return dataclasses.replace(REF, time_s=t)


def test_integral_removes_the_steady_error_of_a_10_percent_mass_mismatch() -> None:
    plain = _fly(UCFASController(P), _hover, 12.0, 0.004, PLANT_MASS)
    integ = _fly(UCFASController(P, integral=IntegralAction()), _hover, 12.0, 0.004, PLANT_MASS)
    _, s, r, _ = plain[-1]
    # plain UC-FAS settles low: u0 = g m_plant/m_ctrl -> zbar = -(0.1 g)/a0 = -0.049 m (NED: +0.049 m)
    assert s.position_ned_m[2] - r.position_ned_m[2] == pytest.approx(0.1 * P.gravity_mps2 / 20.0, rel=1e-3)
    for _, s, r, out in integ[-250:]:  # the last second
        err = [a - b for a, b in zip(s.position_ned_m, r.position_ned_m)]
        assert max(abs(e) for e in err) < 1e-5, err
        assert abs(math.remainder(s.euler_rad[2] - r.yaw_rad, 2 * math.pi)) < 1e-6
        assert out.limits == Limit.NONE
    d = integ[-1][3].diagnostics
    # the integral holds the missing 10 % of the weight: b0 xi = -(0.1 g)  (model z up)
    assert IntegralAction().z[0] * d.integral_z_m_s == pytest.approx(-0.1 * P.gravity_mps2, rel=1e-4)
    assert integ[-1][3].command.thrust_n == pytest.approx(PLANT_MASS * P.gravity_mps2, rel=1e-6)


def test_integral_removes_the_error_of_a_thrust_scale_mismatch_while_climbing() -> None:
    """Constant-velocity climb with a 15 % weaker plant: the integral removes the z error too."""

    def climb(t: float) -> ReferenceSample:
        return ReferenceSample(t, (0.0, 0.0, -1.5 - 0.2 * t), (0.0, 0.0, -0.2))

    log = _fly(UCFASController(P, integral=IntegralAction()), climb, 10.0, 0.004, P.mass_kg / 0.85)
    _, s, r, _ = log[-1]
    assert abs(s.position_ned_m[2] - r.position_ned_m[2]) < 1e-5


def _aug_errors(t, s: VehicleState, r: ReferenceSample, d) -> dict[str, np.ndarray]:
    """Augmented model-frame error states [xi, e, e', ...] of each loop."""
    ez = -(s.position_ned_m[2] - r.position_ned_m[2])
    ezd = -(s.velocity_ned_mps[2] - r.velocity_ned_mps[2])
    ex = [
        s.position_ned_m[0] - r.position_ned_m[0],
        s.velocity_ned_mps[0] - r.velocity_ned_mps[0],
        d.accel_model_mps2[0] - r.acceleration_ned_mps2[0],
        d.jerk_model_mps3[0] - r.jerk_ned_mps3[0],
    ]
    ey = [
        -(s.position_ned_m[1] - r.position_ned_m[1]),
        -(s.velocity_ned_mps[1] - r.velocity_ned_mps[1]),
        d.accel_model_mps2[1] + r.acceleration_ned_mps2[1],
        d.jerk_model_mps3[1] + r.jerk_ned_mps3[1],
    ]
    return {
        "z": np.array([d.integral_z_m_s, ez, ezd]),
        "x": np.array([d.integral_xy_m_s[0], *ex]),
        "y": np.array([d.integral_xy_m_s[1], *ey]),
    }


def test_augmented_closed_loop_is_the_designed_linear_system() -> None:
    """With the exact plant the augmented errors follow expm of the 3rd/5th-order design (to O(dt)).

    (Anti-windup limits raised so the transient integral is not clipped.)
    """
    big = {"z_limit_mps2": 1e3, "yaw_limit_radps2": 1e3, "xy_limit_mps2": 1e3}
    integ = IntegralAction.from_poles(z=[-3, -4, -5], yaw=[-3, -4, -5], x=[-3, -4, -5, -6, -7], **big)
    ctrl = UCFASController(P, integral=integ)

    helix = Helix(
        center_ned_m=(0.0, 0.0, -2.0), radius_m=1.0, angular_rate_radps=0.5, climb_rate_mps=0.1,
        duration_s=100.0,
    ).sample
    log = _fly(ctrl, helix, 2.0, 5e-4, P.mass_kg, start=(1.2, 0.2, -1.7))
    e0 = _aug_errors(*log[0][:3], log[0][3].diagnostics)
    assert e0["z"][0] == 0.0 and abs(e0["z"][1]) > 0.2
    worst = 0.0
    for t, s, r, out in log[::100]:
        got = _aug_errors(t, s, r, out.diagnostics)
        for name, row in (("z", integ.z), ("x", integ.x), ("y", integ.y)):
            want = scipy.linalg.expm(companion_matrix(np.array([row]), len(row)) * t) @ e0[name]
            dev = np.abs(got[name] - want)[:3] / np.maximum(1.0, np.abs(e0[name][:3]))
            worst = max(worst, float(np.max(dev)))
    assert worst < 2e-3, worst


def test_time_handling_first_call_backwards_and_gaps() -> None:
    ia = IntegralAction(max_dt_s=0.05)
    c = UCFASController(P, integral=ia)
    low = dataclasses.replace(HOVER, position_ned_m=(0.0, 0.0, -1.9))  # 0.1 m below: model zbar = -0.1
    ref = ReferenceSample(0.0, (0.0, 0.0, -2.0))

    def at(t: float):
        return c.compute(dataclasses.replace(low, time_s=t), ref).diagnostics

    d = at(100.0)
    assert d.dt_s == 0.0 and d.integral_z_m_s == 0.0  # first call: nothing to integrate over
    d = at(100.01)
    assert d.dt_s == pytest.approx(0.01) and d.integral_z_m_s == pytest.approx(-0.1 * 0.01)
    d = at(99.0)  # time went backwards: no integration, time base restarts
    assert d.dt_s == 0.0 and d.integral_z_m_s == pytest.approx(-0.001)
    d = at(99.004)
    assert d.dt_s == pytest.approx(0.004) and d.integral_z_m_s == pytest.approx(-0.001 - 0.0004)
    d = at(1e6)  # huge gap: clamped
    assert d.dt_s == 0.05 and d.integral_z_m_s == pytest.approx(-0.0014 - 0.005)
    d = at(1e6)  # same time again: dt = 0
    assert d.dt_s == 0.0
    c.reset()
    d = at(5.0)
    assert d.dt_s == 0.0 and d.integral_z_m_s == 0.0


def test_anti_windup_band_clip_and_hold_outside_the_band() -> None:
    """The correction to the plain law stays in its band (xi back-calculated); outside the error
    band, or after a saturated/guarded command, it is held and nothing integrates."""
    g = P.gravity_mps2
    a0, (b0, b1, _) = UCFASGains.paper().z[0], IntegralAction().z
    ia = IntegralAction(z_limit_mps2=1.0)
    c = UCFASController(P, integral=ia)
    low = dataclasses.replace(HOVER, position_ned_m=(0.0, 0.0, -1.9))  # 0.1 m low: inside the 0.5 m band
    ref = ReferenceSample(0.0, (0.0, 0.0, -2.0))
    for k in range(2000):
        d = c.compute(dataclasses.replace(low, time_s=k * 0.01), ref).diagnostics
    assert d.integral_engaged == 1
    # correction clipped at +1 m/s^2 (model z up: pushes up), xi back-calculated to match it
    assert d.u0 == pytest.approx(a0 * 0.1 + g + 1.0, rel=1e-12)
    assert b0 * d.integral_z_m_s + (b1 - a0) * -0.1 == pytest.approx(-1.0, rel=1e-12)
    # inside the band, unsaturated: integrates; 22 m low (outside, thrust saturates): held
    c2 = UCFASController(P, integral=IntegralAction())
    far = dataclasses.replace(HOVER, position_ned_m=(0.0, 0.0, 20.0))
    o0 = c2.compute(dataclasses.replace(low, time_s=0.0), ref)
    o1 = c2.compute(dataclasses.replace(low, time_s=0.01), ref)
    assert o0.limits == o1.limits == Limit.NONE and o1.diagnostics.integral_z_m_s < 0.0
    assert o1.diagnostics.integral_engaged == 1 and o1.diagnostics.dt_s == pytest.approx(0.01)
    held = b0 * o1.diagnostics.integral_z_m_s + (b1 - a0) * -0.1  # the correction at o1
    outs = [c2.compute(dataclasses.replace(far, time_s=0.02 + k * 0.01), ref) for k in range(4)]
    for o in outs:
        d = o.diagnostics
        assert o.limits & Limit.THRUST_HIGH and d.integral_engaged == 0 and d.dt_s == 0.0
        assert d.u0 == pytest.approx(a0 * 22.0 + g - held, rel=1e-12)  # the plain law + the held correction
        assert b0 * d.integral_z_m_s + (b1 - a0) * -22.0 == pytest.approx(held, rel=1e-9)
    # back inside the band: the first step after a saturated command is still held
    back = c2.compute(dataclasses.replace(low, time_s=0.1), ref).diagnostics
    assert back.integral_engaged == 0 and back.integral_z_m_s == pytest.approx(o1.diagnostics.integral_z_m_s)
    back = c2.compute(dataclasses.replace(low, time_s=0.11), ref).diagnostics
    assert back.integral_engaged == 1 and back.integral_z_m_s < o1.diagnostics.integral_z_m_s
    # a guard holds it too, and the time base keeps going
    c3 = UCFASController(P, integral=IntegralAction())
    c3.compute(dataclasses.replace(low, time_s=0.0), ref)
    xi1 = c3.compute(dataclasses.replace(low, time_s=0.01), ref).diagnostics.integral_z_m_s
    gd = c3.compute(dataclasses.replace(low, time_s=0.02, euler_rad=(1.55, 0.0, 0.0)), ref)
    assert gd.limits & Limit.GUARD_ATTITUDE and gd.diagnostics.integral_z_m_s == xi1
    after = c3.compute(dataclasses.replace(low, time_s=0.03), ref).diagnostics
    assert after.integral_z_m_s == pytest.approx(xi1, rel=1e-12)  # first step after a guard: held
    after = c3.compute(dataclasses.replace(low, time_s=0.04), ref).diagnostics
    assert after.dt_s == pytest.approx(0.01) and after.integral_z_m_s < xi1
    # yaw outside its band (1 rad) holds everything although the position is inside
    c4 = UCFASController(P, integral=IntegralAction())
    yawed = dataclasses.replace(low, euler_rad=(0.0, 0.0, 1.0))
    d4 = [c4.compute(dataclasses.replace(yawed, time_s=k * 0.01), ref).diagnostics for k in range(3)]
    plain = UCFASController(P).compute(dataclasses.replace(yawed, time_s=0.02), ref)
    assert all(d.integral_engaged == 0 and d.dt_s == 0.0 for d in d4)
    assert d4[-1].u0 == plain.diagnostics.u0 and d4[-1].u1 == plain.diagnostics.u1  # held at 0: the plain law


def test_integral_action_design_and_validation() -> None:
    ia = IntegralAction()
    assert ia == IntegralAction.augment(UCFASGains.paper(), -2.0)
    np.testing.assert_allclose(sorted(polynomial_roots(ia.z).real), [-5, -4, -2], atol=1e-9)
    np.testing.assert_allclose(sorted(polynomial_roots(ia.x).real), [-8, -7, -6, -5, -2], atol=1e-6)
    fp = IntegralAction.from_poles(z=[-1, -2 + 1j, -2 - 1j], yaw=[-1, -2, -3], x=[-1, -2, -3, -4, -5])
    assert fp.z == pytest.approx((5.0, 9.0, 5.0)) and fp.y == fp.x
    assert IntegralAction.from_dict(json.loads(json.dumps(fp.to_dict()))) == fp
    with pytest.raises(GainDesignError, match="Hurwitz"):
        IntegralAction(z=(1.0, 1.0, 1.0))  # s^3 + s^2 + s + 1 = (s + 1)(s^2 + 1): marginal
    with pytest.raises(GainDesignError, match="Hurwitz"):
        IntegralAction(x=(1.0, 2.0, -3.0, 4.0, 5.0))
    with pytest.raises(GainDesignError, match="3 finite"):
        IntegralAction(z=(1.0, 2.0))
    with pytest.raises(GainDesignError, match="positive"):
        IntegralAction(max_dt_s=0.0)
    with pytest.raises(GainDesignError, match="negative"):
        IntegralAction.augment(UCFASGains.paper(), 1.0)
    with pytest.raises(GainDesignError, match="needs 5 poles"):
        IntegralAction.from_poles(z=[-1, -2, -3], yaw=[-1, -2, -3], x=[-1, -2])


def test_integral_removes_the_steady_error_of_a_constant_force() -> None:
    """A constant horizontal force (wind) of (0.3, -0.2, 0) N NED: plain UC-FAS settles off by
    a2 d / a0 per axis (d = F/m; the model-predicted x'' is -d at rest). With integral action,
    and a vertical component added, the error goes away."""
    results = {}
    for name, integral, force in (
        ("plain", None, (0.3, -0.2, 0.0)),
        ("integral", IntegralAction(), (0.3, -0.2, 0.1)),
    ):
        ctrl = UCFASController(P, integral=integral)
        rb = RigidBody(
            P.mass_kg,
            P.inertia_kgm2,
            P.gravity_mps2,
            RigidBodyState(
                (0.0, 0.0, -1.5), (0.0, 0.0, 0.0), euler_zyx_to_quat(0.0, 0.0, 0.2), (0.0, 0.0, 0.0)
            ),
        )
        dt = 0.004
        for k in range(round(15.0 / dt)):
            st = rb.state
            s = st.vehicle_state(k * dt)
            out = ctrl.compute(s, REF)
            assert out.limits == Limit.NONE
            rb.step(dt, out.command.thrust_n, out.command.torque_frd_nm, force)
        results[name] = [a - b for a, b in zip(s.position_ned_m, REF.position_ned_m)]
    a0, a2 = UCFASGains.paper().x[0], UCFASGains.paper().x[2]
    assert results["plain"][0] == pytest.approx(a2 * 0.3 / P.mass_kg / a0, rel=1e-6)
    assert results["plain"][1] == pytest.approx(a2 * -0.2 / P.mass_kg / a0, rel=1e-6)
    assert max(abs(e) for e in results["integral"]) < 1e-9
