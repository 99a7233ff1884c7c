"""Every UC-FAS closed form in ucfas_mav.core.kinematics against an independent sympy derivation.

The sympy side starts from first principles only: the rotation matrix R = Rz(psi) Ry(theta)
Rx(phi) (body rates from R^T R'), the thrust direction R e3 of (a1), Euler's equations
(a3), and plain differentiation. 200 seeded random states per check, away from the
90-degree singularity. Marked slow (the symbolic derivation takes ~10-20 s); the fast
finite-difference checks of the same closed forms are in test_kinematics_consistency.py.
"""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
import sympy as sp

from ucfas_mav.core import kinematics as kin

pytestmark = pytest.mark.slow

N_STATES = 200
J = (0.0019005, 0.0019536, 0.0036894)

t = sp.Symbol("t", real=True)
PHI, THETA, PSI = (sp.Function(n, real=True)(t) for n in ("phi", "theta", "psi"))
U0 = sp.Function("u0", real=True)(t)
# plain symbols for evaluation
ph, th, ps = sp.symbols("ph th ps", real=True)
dph, dth, dps = sp.symbols("dph dth dps", real=True)
ddph, ddth, ddps = sp.symbols("ddph ddth ddps", real=True)
u0, du0, ddu0 = sp.symbols("u0 du0 ddu0", real=True)
p_, q_, r_ = sp.symbols("p q r", real=True)
tx_, ty_, tz_ = sp.symbols("tx ty tz", real=True)


def _plain(expr: sp.Expr) -> sp.Expr:
    """Replace functions of t and their derivatives by plain symbols."""
    reps = [
        (sp.Derivative(PHI, (t, 2)), ddph),
        (sp.Derivative(THETA, (t, 2)), ddth),
        (sp.Derivative(PSI, (t, 2)), ddps),
        (sp.Derivative(U0, (t, 2)), ddu0),
        (sp.Derivative(PHI, t), dph),
        (sp.Derivative(THETA, t), dth),
        (sp.Derivative(PSI, t), dps),
        (sp.Derivative(U0, t), du0),
        (PHI, ph),
        (THETA, th),
        (PSI, ps),
        (U0, u0),
    ]
    for a, b in reps:
        expr = expr.subs(a, b)
    return expr


def _lam(args, expr, _module="math"):
    """lambdify with matrices as nested lists (the math module has no Matrix)."""
    if isinstance(expr, sp.MatrixBase):
        expr = expr.tolist()
    return sp.lambdify(args, expr, _module)


def _rx(a):
    return sp.Matrix([[1, 0, 0], [0, sp.cos(a), -sp.sin(a)], [0, sp.sin(a), sp.cos(a)]])


def _ry(a):
    return sp.Matrix([[sp.cos(a), 0, sp.sin(a)], [0, 1, 0], [-sp.sin(a), 0, sp.cos(a)]])


def _rz(a):
    return sp.Matrix([[sp.cos(a), -sp.sin(a), 0], [sp.sin(a), sp.cos(a), 0], [0, 0, 1]])


def _rates_matrix(rot: sp.Matrix, body: bool) -> sp.Matrix:
    """E with omega = E(Phi) Phi' (body rates from R^T R', or world rates from R' R^T)."""
    w = rot.T * rot.diff(t) if body else rot.diff(t) * rot.T
    omega = sp.Matrix([w[2, 1], w[0, 2], w[1, 0]])
    omega = _plain(omega)
    return sp.Matrix([[sp.diff(omega[i], v) for v in (dph, dth, dps)] for i in range(3)])


@pytest.fixture(scope="module")
def sym() -> dict[str, object]:
    """Lambdified sympy reference expressions."""
    rot = _rz(PSI) * _ry(THETA) * _rx(PHI)
    e_zyx = _rates_matrix(rot, body=True).applyfunc(sp.trigsimp)
    m_zyx = e_zyx.inv(method="LU").applyfunc(sp.simplify)
    m_printed = sp.Matrix(
        [
            [1, sp.sin(ph) * sp.tan(th), -sp.cos(ph) * sp.tan(th)],
            [0, sp.cos(ph), sp.sin(ph)],
            [0, -sp.sin(ph) / sp.cos(th), sp.cos(ph) / sp.cos(th)],
        ]
    )
    e_xyz_world = _rates_matrix(_rx(PHI) * _ry(THETA) * _rz(PSI), body=False).applyfunc(sp.trigsimp)
    # thrust direction of (a1) and f = b3 / (cos phi cos theta)
    b3 = _plain(rot[:, 2]).applyfunc(sp.trigsimp)
    fx = b3[0] / (sp.cos(ph) * sp.cos(th))
    fy = b3[1] / (sp.cos(ph) * sp.cos(th))
    subs_t = {ph: PHI, th: THETA, ps: PSI}
    out: dict[str, object] = {}
    args_m = (ph, th)
    for name, m in (("zyx", m_zyx), ("as-printed", m_printed)):
        mdot = m.diff(ph) * dph + m.diff(th) * dth
        lam = sp.Matrix([p_, q_, r_])
        phid = m * lam
        mdot_l = mdot.subs({dph: phid[0], dth: phid[1]})
        lring = sp.Matrix(
            [(J[1] - J[2]) / J[0] * q_ * r_, (J[2] - J[0]) / J[1] * p_ * r_, (J[0] - J[1]) / J[2] * p_ * q_]
        )
        uring = sp.Matrix([tx_ / J[0], ty_ / J[1], tz_ / J[2]])
        ubar = mdot_l * lam + m * (lring + uring)
        out[f"M_{name}"] = _lam(args_m, m, "math")
        out[f"Minv_{name}"] = _lam(args_m, m.inv(method="LU").applyfunc(sp.simplify), "math")
        out[f"Mdot_{name}"] = _lam((ph, th, dph, dth), mdot, "math")
        out[f"ubar_{name}"] = _lam((ph, th, p_, q_, r_, tx_, ty_, tz_), ubar, "math")
    out["E_xyz_world"] = _lam(args_m, e_xyz_world, "math")
    vars3 = (ph, th, ps)
    for axis, f in (("x", fx), ("y", fy)):
        grad = [sp.diff(f, v) for v in vars3]
        out[f"f_{axis}"] = _lam(vars3, f, "math")
        out[f"gamma_{axis}"] = _lam(vars3, grad, "math")
        gdot = [_plain(sp.diff(g.subs(subs_t), t)) for g in grad]
        out[f"gamma_dot_{axis}"] = _lam((*vars3, dph, dth, dps), gdot, "math")
        # x'' = u0 f  ->  x'''' = g + G (phi'', theta''), u1 = psi''
        x2 = U0 * f.subs(subs_t)
        x3 = _plain(sp.diff(x2, t))
        x4 = _plain(sp.diff(x2, t, 2))
        big_g = [sp.diff(x4, ddph), sp.diff(x4, ddth)]
        drift = x4.subs({ddph: 0, ddth: 0})
        out[f"x3_{axis}"] = _lam((*vars3, dph, dth, dps, u0, du0), x3, "math")
        out[f"G_{axis}"] = _lam((*vars3, u0), big_g, "math")
        out[f"g_{axis}"] = _lam((*vars3, dph, dth, dps, u0, du0, ddu0, ddps), drift, "math")
    return out


def _states(seed: int = 1234):
    rng = random.Random(seed)
    for _ in range(N_STATES):
        yield {
            "phi": rng.uniform(-1.2, 1.2),
            "theta": rng.uniform(-1.2, 1.2),
            "psi": rng.uniform(-4.0, 4.0),
            "rates": (rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3)),
            "erates": (rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3)),
            "torque": (rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5)),
            "u0": rng.uniform(0.5, 20.0),
            "du0": rng.uniform(-5, 5),
            "ddu0": rng.uniform(-20, 20),
            "u1": rng.uniform(-5, 5),
        }


def _close(a, b, rtol=1e-9, atol=1e-9) -> None:
    a_ = np.asarray(a, dtype=float)
    np.testing.assert_allclose(a_, np.asarray(b, dtype=float).reshape(a_.shape), rtol=rtol, atol=atol)


@pytest.mark.parametrize("conv", ["zyx", "as-printed"])
def test_euler_rate_matrix_inverse_and_derivative(sym, conv: str) -> None:
    for s in _states():
        ph_, th_ = s["phi"], s["theta"]
        _close(kin.euler_rate_matrix(ph_, th_, conv), sym[f"M_{conv}"](ph_, th_))
        _close(kin.euler_rate_matrix_inv(ph_, th_, conv), sym[f"Minv_{conv}"](ph_, th_))
        a, b, _ = s["erates"]
        _close(kin.euler_rate_matrix_dot(ph_, th_, a, b, conv), sym[f"Mdot_{conv}"](ph_, th_, a, b))
        lam = s["rates"]
        _close(
            kin.body_rates(ph_, th_, kin.euler_rates(ph_, th_, lam, conv), conv), lam, rtol=1e-12, atol=1e-12
        )


def test_zyx_matrix_is_the_physical_one_and_printed_is_xyz_world_rates(sym) -> None:
    """zyx M comes from the body rates of Rz Ry Rx (checked above via sympy's E^-1); the
    printed (a2) matrix is instead the inverse of the world-frame rate map of Rx Ry Rz."""
    for s in _states(7):
        ph_, th_ = s["phi"], s["theta"]
        _close(kin.euler_rate_matrix_inv(ph_, th_, "as-printed"), sym["E_xyz_world"](ph_, th_))
        # and the two conventions really differ
        m_zyx, m_printed = (
            kin.euler_rate_matrix(ph_, th_, "zyx"),
            kin.euler_rate_matrix(ph_, th_, "as-printed"),
        )
        assert not np.allclose(m_zyx, m_printed)


def test_f_gamma_gamma_dot(sym) -> None:
    for s in _states():
        a = (s["phi"], s["theta"], s["psi"])
        d = s["erates"]
        _close(kin.f_x(*a), sym["f_x"](*a))
        _close(kin.f_y(*a), sym["f_y"](*a))
        _close(kin.gamma_x(*a), sym["gamma_x"](*a))
        _close(kin.gamma_y(*a), sym["gamma_y"](*a))
        _close(kin.gamma_x_dot(*a, d), sym["gamma_dot_x"](*a, *d))
        _close(kin.gamma_y_dot(*a, d), sym["gamma_dot_y"](*a, *d))
        hx, hy = np.array(kin.hessian_f_x(*a)), np.array(kin.hessian_f_y(*a))
        _close(hx, hx.T, rtol=0, atol=0)
        _close(hy, hy.T, rtol=0, atol=0)


def test_position_derivatives_g_x_and_g_x_matrix(sym) -> None:
    for s in _states():
        a = (s["phi"], s["theta"], s["psi"])
        d = s["erates"]
        (xdd, ydd), (x3, y3) = kin.position_derivatives(*a, d, s["u0"], s["du0"])
        _close((xdd, ydd), (s["u0"] * sym["f_x"](*a), s["u0"] * sym["f_y"](*a)))
        _close((x3, y3), (sym["x3_x"](*a, *d, s["u0"], s["du0"]), sym["x3_y"](*a, *d, s["u0"], s["du0"])))
        g = kin.g_x_vector(*a, d, s["u0"], s["du0"], s["ddu0"], s["u1"])
        _close(
            g,
            (
                sym["g_x"](*a, *d, s["u0"], s["du0"], s["ddu0"], s["u1"]),
                sym["g_y"](*a, *d, s["u0"], s["du0"], s["ddu0"], s["u1"]),
            ),
            rtol=1e-9,
            atol=1e-7,
        )
        gm = kin.g_x_matrix(*a, s["u0"])
        _close(gm, (sym["G_x"](*a, s["u0"]), sym["G_y"](*a, s["u0"])))
        det = kin.det_g_x_matrix(s["phi"], s["theta"], s["u0"])
        _close(det, np.linalg.det(np.array(gm)), rtol=1e-9, atol=0)
        _close(det, s["u0"] ** 2 / (math.cos(s["theta"]) ** 3 * math.cos(s["phi"]) ** 2), rtol=1e-12, atol=0)


@pytest.mark.parametrize("conv", ["zyx", "as-printed"])
def test_input_transformation_and_its_inverse(sym, conv: str) -> None:
    for s in _states():
        ph_, th_ = s["phi"], s["theta"]
        lam, tau = s["rates"], s["torque"]
        ubar = kin.input_transformation(ph_, th_, lam, tau, J, conv)
        _close(ubar, sym[f"ubar_{conv}"](ph_, th_, *lam, *tau))
        back = kin.torque_from_ubar(ph_, th_, lam, ubar, J, conv)
        _close(back, tau, rtol=1e-9, atol=1e-12)
        ub = (s["u1"], s["du0"], s["ddu0"])
        _close(
            kin.input_transformation(
                ph_, th_, lam, kin.torque_from_ubar(ph_, th_, lam, ub, J, conv), J, conv
            ),
            ub,
            rtol=1e-9,
            atol=1e-9,
        )
