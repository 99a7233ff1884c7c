"""The controller's inlined hot path equals the law assembled from ucfas_mav.core.kinematics and numpy.

compute() is written with plain floats for speed (heading-frame solve of u2, fused
Hessian forms); here the paper's law is rebuilt term by term from the tested closed forms
(kinematics.py) with numpy's solver, at 200 random states, for both conventions and with
integral action.
"""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from ucfas_mav.control.ucfas import IntegralAction, UCFASController
from ucfas_mav.core import kinematics as kin
from ucfas_mav.core.frames import euler_ned_to_model, ned_to_model, rates_frd_to_model, torque_model_to_frd
from ucfas_mav.core.gains import UCFASGains
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.types import Limit, ReferenceSample, VehicleState

P = VehicleParams.paper().with_(thrust_max_n=1e9, thrust_min_n=-1e9, torque_max_nm=(1e9, 1e9, 1e9))
GAINS = UCFASGains.from_poles(
    z=[-2, -3], yaw=[-1 + 1j, -1 - 1j], x=[-2, -3, -4, -5], y=[-1, -2 + 2j, -2 - 2j, -6]
)


def _reference_law(
    ctrl: UCFASController, st: VehicleState, rf: ReferenceSample, xi=(0.0, 0.0, 0.0, 0.0), z_linear=True
):
    """The law; with integral action ``xi`` are the (back-calculated) integral states, and
    ``z_linear=False`` means the z correction was held or clipped (derivatives from the plain row)."""
    conv = ctrl.kinematics
    g = P.gravity_mps2
    # model frame, through ucfas_mav.core.frames (the hot path inlines the same sign flips)
    x, y, z = ned_to_model(st.position_ned_m)
    vx, vy, vz = ned_to_model(st.velocity_ned_mps)
    phi, th, psi = euler_ned_to_model(st.euler_rad)
    lam = rates_frd_to_model(st.rates_frd_radps)
    rp, rv, ra, rj, rs = (
        np.array(ned_to_model(v))
        for v in (
            rf.position_ned_m,
            rf.velocity_ned_mps,
            rf.acceleration_ned_mps2,
            rf.jerk_ned_mps3,
            rf.snap_ned_mps4,
        )
    )
    _, _, ryaw = euler_ned_to_model((0.0, 0.0, rf.yaw_rad))
    ryawd, ryawdd = -rf.yaw_rate_radps, -rf.yaw_accel_radps2  # yaw derivatives flip like yaw
    dphi = kin.euler_rates(phi, th, lam, conv)
    integ = ctrl.integral
    ez, ezd = z - rp[2], vz - rv[2]
    if integ is None:
        a0, a1 = ctrl.gains.z
        u0 = -(a0 * ez + a1 * ezd) + g + ra[2]
        ezdd = u0 - g - ra[2]
        u0d = -(a0 * ezd + a1 * ezdd) + rj[2]
        u0dd = -(a0 * ezdd + a1 * (u0d - rj[2])) + rs[2]
    else:
        b0, b1, b2 = integ.z
        u0 = -(b0 * xi[0] + b1 * ez + b2 * ezd) + g + ra[2]
        ezdd = u0 - g - ra[2]
        if z_linear:
            u0d = -(b0 * ez + b1 * ezd + b2 * ezdd) + rj[2]
            u0dd = -(b0 * ezd + b1 * ezdd + b2 * (u0d - rj[2])) + rs[2]
        else:  # constant correction: the plain row's derivatives
            a0, a1 = ctrl.gains.z
            u0d = -(a0 * ezd + a1 * ezdd) + rj[2]
            u0dd = -(a0 * ezdd + a1 * (u0d - rj[2])) + rs[2]
    epsi = math.remainder(psi - ryaw, 2 * math.pi)
    epsid = dphi[2] - ryawd
    if integ is None:
        u1 = -(ctrl.gains.yaw[0] * epsi + ctrl.gains.yaw[1] * epsid) + ryawdd
    else:
        c0, c1, c2 = integ.yaw
        u1 = -(c0 * xi[1] + c1 * epsi + c2 * epsid) + ryawdd
    acc, jerk = kin.position_derivatives(phi, th, psi, dphi, u0, u0d)
    w = []
    for k, pos, vel in ((0, x, vx), (1, y, vy)):
        e = [pos - rp[k], vel - rv[k], acc[k] - ra[k], jerk[k] - rj[k]]
        if integ is None:
            row = ctrl.gains.x if k == 0 else ctrl.gains.y
            w.append(-float(np.dot(row, e)) + rs[k])
        else:
            row = integ.x if k == 0 else integ.y
            w.append(-float(np.dot(row, [xi[2 + k], *e])) + rs[k])
    gvec = np.array(kin.g_x_vector(phi, th, psi, dphi, u0, u0d, u0dd, u1))
    gmat = np.array(kin.g_x_matrix(phi, th, psi, u0))
    u2 = np.linalg.solve(gmat, np.array(w) - gvec)
    tau_m = kin.torque_from_ubar(phi, th, lam, (u2[0], u2[1], u1), P.inertia_kgm2, conv)
    thrust = kin.thrust_from_u0(u0, phi, th, P.mass_kg)
    return {
        "u0": u0,
        "u0_dot": u0d,
        "u0_ddot": u0dd,
        "u1": u1,
        "u2": tuple(u2),
        "det_gx": kin.det_g_x_matrix(phi, th, u0),
        "thrust": thrust,
        "torque_frd": torque_model_to_frd(tau_m),
        "acc": acc,
        "jerk": jerk,
    }


def _random(rng: random.Random, t: float) -> tuple[VehicleState, ReferenceSample]:
    def v(a: float) -> tuple[float, float, float]:
        return (rng.uniform(-a, a), rng.uniform(-a, a), rng.uniform(-a, a))

    st = VehicleState(
        t, v(3), v(2), (rng.uniform(-1.2, 1.2), rng.uniform(-1.2, 1.2), rng.uniform(-4, 4)), v(2)
    )
    ref = ReferenceSample(
        t, v(3), v(2), v(2), v(2), v(2), rng.uniform(-4, 4), rng.uniform(-1, 1), rng.uniform(-1, 1)
    )
    return st, ref


def _check(d, want, out) -> None:
    def close(a, b, tol=1e-9):
        a, b = np.atleast_1d(np.asarray(a, float)), np.atleast_1d(np.asarray(b, float))
        np.testing.assert_allclose(a, b, rtol=tol, atol=tol * max(1.0, float(np.max(np.abs(b)))))

    close(d.u0, want["u0"])
    close(d.u0_dot, want["u0_dot"])
    close(d.u0_ddot, want["u0_ddot"])
    close(d.u1, want["u1"])
    close(d.u2, want["u2"], 1e-8)
    close(d.det_gx, want["det_gx"])
    close(d.accel_model_mps2, want["acc"])
    close(d.jerk_model_mps3, want["jerk"])
    close(d.thrust_unsat_n, want["thrust"])
    close(d.torque_unsat_frd_nm, want["torque_frd"], 1e-8)
    assert out.command.thrust_n == d.thrust_unsat_n
    assert out.command.torque_frd_nm == d.torque_unsat_frd_nm


@pytest.mark.parametrize("conv", ["zyx", "as-printed"])
def test_hot_path_equals_the_law_from_the_closed_forms(conv: str) -> None:
    ctrl = UCFASController(P, GAINS, kinematics=conv, attitude_limit_rad=1.3)
    rng = random.Random(77)
    checked = 0
    for _ in range(200):
        st, ref = _random(rng, 0.0)
        out = ctrl.compute(st, ref)
        if out.limits & Limit.GUARD_U0:
            continue
        assert out.limits == Limit.NONE
        _check(out.diagnostics, _reference_law(ctrl, st, ref), out)
        checked += 1
    assert checked > 100


_BIG = {"z_limit_mps2": 1e3, "yaw_limit_radps2": 1e3, "xy_limit_mps2": 1e3}
_WIDE = {"engage_position_m": 1e3, "engage_yaw_rad": 4.0}


@pytest.mark.parametrize(
    "limits", [{**_BIG, **_WIDE}, _WIDE, {}], ids=["linear", "clipped", "default-band"]
)
def test_hot_path_with_integral_action(limits: dict) -> None:
    """Engaged, clipped (back-calculated) and held (outside the band) corrections all equal the law."""
    ia = IntegralAction(**limits)
    ctrl = UCFASController(P, GAINS, integral=ia, attitude_limit_rad=1.3)
    rng = random.Random(78)
    checked = engaged = linear = 0
    for k in range(200):
        st, ref = _random(rng, 0.01 * k)
        out = ctrl.compute(st, ref)
        d = out.diagnostics
        if out.limits & Limit.GUARD_U0:
            continue
        xi = (d.integral_z_m_s, d.integral_yaw_rad_s, *d.integral_xy_m_s)
        ez = -(st.position_ned_m[2] - ref.position_ned_m[2])
        ezd = -(st.velocity_ned_mps[2] - ref.velocity_ned_mps[2])
        (a0, a1), (b0, b1, b2) = GAINS.z, ia.z
        corr_z = b0 * xi[0] + (b1 - a0) * ez + (b2 - a1) * ezd
        z_linear = bool(d.integral_engaged) and abs(corr_z) < ia.z_limit_mps2 * (1 - 1e-9)
        engaged += d.integral_engaged
        linear += z_linear
        assert abs(corr_z) <= ia.z_limit_mps2 * (1 + 1e-9)  # the correction never leaves the band
        _check(d, _reference_law(ctrl, st, ref, xi, z_linear), out)
        checked += 1
    assert checked > 100
    if limits == {**_BIG, **_WIDE}:
        assert engaged == linear > 100
    elif limits == _WIDE:
        assert engaged > 50 and 0 < linear < engaged
    else:
        assert engaged == linear == 0  # random states are far outside the 0.5 m band
