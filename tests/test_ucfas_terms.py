"""The UC-FAS law's shared closed-form terms: against the sympy-checked kinematics, and the
same numbers on floats (the controller) as on numpy arrays (the batched law)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ucfas_mav.control._ucfas_terms import heading_frame_terms, input_inversion, model_frame_terms
from ucfas_mav.core import kinematics as kin

CONVENTIONS = (("zyx", False), ("as-printed", True))


def _cases(n: int, seed: int) -> np.ndarray:
    """Rows of (phi, theta, psi, p, q, r, u0, u0', u0'', u1, wx, wy) in the model frame."""
    rng = np.random.default_rng(seed)
    c = rng.normal(size=(n, 12))
    c[:, 0:2] *= 0.6  # roll, pitch [rad], inside the attitude limit
    c[:, 2] *= 2.0
    c[:, 6] = 9.81 + rng.normal(size=n)  # u0 > 0 [m/s^2]
    return c


def _chain(phi, th, psi, p, q, r, u0, u0d, u0dd, u1, wx, wy, printed, trig):
    sin, cos = trig
    sp, cp, st, ct, ss, cs = sin(phi), cos(phi), sin(th), cos(th), sin(psi), cos(psi)
    sec_t, tt, sec_p, tp, phid, thd, psid, md1, md2, md3 = model_frame_terms(
        p, q, r, sp, cp, st, ct, printed, *([0.0] * 15)
    )[:10]
    sec_t2, big_a, tps, d_u, d_w, xdd, ydd, xddd, yddd = heading_frame_terms(
        sec_t, tt, sec_p, tp, phid, thd, psid, u0, u0d, u0dd, u1, cs, ss
    )
    inv = input_inversion(
        wx, wy, cs, ss, d_u, d_w, u0, u1, sec_t2, big_a, tps, tt, md1, md2, md3,
        sp, cp, st, ct, p, q, r, 0.03, 0.04, 0.05, 1.2, printed,
    )
    return (sec_t, tt, phid, thd, psid, md1, md2, md3, d_u, d_w, xdd, ydd, xddd, yddd, *inv)


@pytest.mark.parametrize(("convention", "printed"), CONVENTIONS)
def test_terms_equal_the_kinematics_closed_forms(convention: str, printed: bool) -> None:
    """Each term against core.kinematics (itself checked against sympy and finite differences)."""
    for row in _cases(200, 3):
        phi, th, psi, p, q, r, u0, u0d, u0dd, u1, wx, wy = (float(v) for v in row)
        (sec_t, tt, phid, thd, psid, md1, md2, md3, d_u, d_w, xdd, ydd, xddd, yddd,
         u2a, u2b, det_gam, tx, ty, tz, thrust) = _chain(
            phi, th, psi, p, q, r, u0, u0d, u0dd, u1, wx, wy, printed, (math.sin, math.cos)
        )
        rates = (p, q, r)
        assert (sec_t, tt) == pytest.approx((1.0 / math.cos(th), math.tan(th)), rel=1e-14)
        assert (phid, thd, psid) == pytest.approx(kin.euler_rates(phi, th, rates, convention), rel=1e-12)
        mdot = kin.euler_rate_matrix_dot(phi, th, phid, thd, convention)
        md = [sum(mdot[i][k] * rates[k] for k in range(3)) for i in range(3)]
        assert (md1, md2, md3) == pytest.approx(md, rel=1e-11, abs=1e-12)
        acc, jerk = kin.position_derivatives(phi, th, psi, (phid, thd, psid), u0, u0d)
        assert (xdd, ydd) == pytest.approx(acc, rel=1e-12, abs=1e-12)
        assert (xddd, yddd) == pytest.approx(jerk, rel=1e-11, abs=1e-11)
        # (d_U, d_W) is g_X in the heading frame: g = R (d_U, d_W)
        cs, ss = math.cos(psi), math.sin(psi)
        g = kin.g_x_vector(phi, th, psi, (phid, thd, psid), u0, u0d, u0dd, u1)
        assert (d_u * cs + d_w * ss, d_u * ss - d_w * cs) == pytest.approx(g, rel=1e-10, abs=1e-10)
        # u2 solves g_X + G_X u2 = w, and the torques give Phi'' = (u2, u1)
        gm = kin.g_x_matrix(phi, th, psi, u0)
        snap = (g[0] + gm[0][0] * u2a + gm[0][1] * u2b, g[1] + gm[1][0] * u2a + gm[1][1] * u2b)
        # rounding relative to the sizes of the terms that cancel, not to the result
        scale = abs(g[0]) + abs(g[1]) + (abs(gm[0][0]) + abs(gm[1][0])) * abs(u2a) + (
            abs(gm[0][1]) + abs(gm[1][1])) * abs(u2b)
        assert snap == pytest.approx((wx, wy), abs=1e-13 * scale + 1e-12)
        assert u0 * u0 * det_gam == pytest.approx(kin.det_g_x_matrix(phi, th, u0), rel=1e-12)
        j = (0.03, 0.04, 0.05)
        want = kin.torque_from_ubar(phi, th, rates, (u2a, u2b, u1), j, convention)
        assert (tx, ty, tz) == pytest.approx(want, rel=1e-10, abs=1e-12)
        assert kin.euler_accel(phi, th, rates, (tx, ty, tz), j, convention) == pytest.approx(
            (u2a, u2b, u1), rel=1e-9, abs=1e-9
        )
        assert thrust == pytest.approx(kin.thrust_from_u0(u0, phi, th, 1.2), rel=1e-13)


def _errors(*args: float) -> tuple:
    """model_frame_terms' tracking errors for (px, py, pz, vx, vy, vz, psi_m, rx, ..., ryaw, ryawd)."""
    return model_frame_terms(0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, False, *args)[10:]


def test_tracking_errors_in_the_model_frame() -> None:
    """y and z change sign (NED -> z up), the yaw error is psi_m + yaw*_ned wrapped to [-pi, pi)."""
    ex, ey, ez, exd, eyd, ezd, epsi, epsid = _errors(
        1.0, 2.0, -3.0, 0.1, 0.2, -0.3, -3.0, 0.5, 1.0, -1.0, 0.0, 0.1, 0.0, 3.5, -0.25
    )
    assert (ex, ey, ez, exd, eyd, ezd) == (0.5, -1.0, 2.0, 0.1, -0.1, 0.3)
    # model yaw -3.0 is NED yaw 3.0; reference NED yaw 3.5: error -0.5 rad, wrapped
    assert epsi == pytest.approx(-3.0 + 3.5, abs=1e-15)
    assert -math.pi <= epsi < math.pi
    assert epsid == -0.25  # psi_m' = 0 here (level, no rates)


@pytest.mark.parametrize(("convention", "printed"), CONVENTIONS)
def test_floats_and_arrays_give_the_same_bits(convention: str, printed: bool) -> None:
    """The controller calls the terms on floats, the batched law on arrays: identical results."""
    cases = _cases(500, 11)
    cols = [cases[:, k] for k in range(12)]
    arrays = _chain(*cols, printed, (np.sin, np.cos))
    err = model_frame_terms(*cols[3:6], *cols[:2], *cols[2:3], cols[1], printed,
                            *[cases[:, k % 12] * (k + 1) for k in range(15)])
    for i, row in enumerate(cases):
        vals = [float(v) for v in row]
        # np.sin/np.cos on floats: the same libm as on arrays, so only the terms are compared
        floats = _chain(*vals, printed, (lambda x: float(np.sin(x)), lambda x: float(np.cos(x))))
        assert [float(a[i]) for a in arrays] == list(floats)
        e = model_frame_terms(*vals[3:6], *vals[:2], vals[2], vals[1], printed,
                              *[float(row[k % 12]) * (k + 1) for k in range(15)])
        assert [float(a[i]) for a in err] == list(e)
