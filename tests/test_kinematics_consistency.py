"""UC-FAS closed forms against finite differences and against simulated rigid-body motion.

Fast companion of test_kinematics_closed_forms.py (sympy, slow). The "truth" here is
either a finite difference of the function itself, or the quaternion rigid body of
sim_vehicle (NED/FRD) mapped to the model frame, or the paper's printed (a2)-(a3)
integrated by RK4 (for the "as-printed" convention).
"""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from ucfas_mav.core import kinematics as kin
from ucfas_mav.core.frames import (
    euler_ned_to_model,
    euler_zyx_to_quat,
    ned_to_model,
    quat_rotate,
    quat_to_euler_zyx,
    rates_frd_to_model,
    torque_model_to_frd,
)
from ucfas_mav.core.rigid_body import RigidBody, RigidBodyState

N_STATES = 200
J = (0.0019005, 0.0019536, 0.0036894)
MASS = 0.625
G = 9.8


def _states(seed: int, n: int = N_STATES):
    rng = random.Random(seed)
    for _ in range(n):
        yield {
            "phi": rng.uniform(-1.2, 1.2),
            "theta": rng.uniform(-1.2, 1.2),
            "psi": rng.uniform(-4.0, 4.0),
            "rates": (rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3)),
            "erates": (rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-3, 3)),
            "eaccel": (rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(-5, 5)),
            "torque": (rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05)),
            "u0": rng.uniform(0.5, 20.0),
            "du0": rng.uniform(-5, 5),
            "ddu0": rng.uniform(-20, 20),
            "thrust": rng.uniform(2.0, 12.0),
        }


def _close(a, b, rtol, atol) -> None:
    a_ = np.asarray(a, dtype=float)
    np.testing.assert_allclose(a_, np.asarray(b, dtype=float).reshape(a_.shape), rtol=rtol, atol=atol)


# --- finite differences of the functions themselves ---------------------------------------


def test_euler_rate_matrix_dot_against_finite_differences() -> None:
    h = 1e-6
    for conv in ("zyx", "as-printed"):
        for s in _states(99):
            ph, th = s["phi"], s["theta"]
            a, b, _ = s["erates"]
            plus = np.array(kin.euler_rate_matrix(ph + a * h, th + b * h, conv))
            minus = np.array(kin.euler_rate_matrix(ph - a * h, th - b * h, conv))
            _close(kin.euler_rate_matrix_dot(ph, th, a, b, conv), (plus - minus) / (2 * h), 1e-6, 1e-6)
            m, minv = kin.euler_rate_matrix(ph, th, conv), kin.euler_rate_matrix_inv(ph, th, conv)
            prod = np.array(m) @ np.array(minv)
            _close(prod, np.eye(3), 0, 1e-12)


def test_gamma_and_gamma_dot_against_finite_differences() -> None:
    h = 1e-6
    for s in _states(5):
        a = np.array([s["phi"], s["theta"], s["psi"]])
        d = np.array(s["erates"])
        for f, gam, gdot in (
            (kin.f_x, kin.gamma_x, kin.gamma_x_dot),
            (kin.f_y, kin.gamma_y, kin.gamma_y_dot),
        ):
            fd = [(f(*(a + h * e)) - f(*(a - h * e))) / (2 * h) for e in np.eye(3)]
            _close(gam(*a), fd, 1e-6, 1e-6)
            fd_dot = (np.array(gam(*(a + h * d))) - np.array(gam(*(a - h * d)))) / (2 * h)
            _close(gdot(*a, tuple(d)), fd_dot, 1e-6, 1e-5)


def test_f_is_the_thrust_direction_over_cos_phi_cos_theta() -> None:
    """x'' = u0 f_x of (a1): the Z-Y-X body z axis over its vertical component."""
    for s in _states(11):
        ph, th, ps = s["phi"], s["theta"], s["psi"]
        q = euler_zyx_to_quat(ph, th, ps)  # same Z-Y-X convention, any frame pair
        b3 = quat_rotate(q, (0.0, 0.0, 1.0))
        _close((kin.f_x(ph, th, ps), kin.f_y(ph, th, ps)), (b3[0] / b3[2], b3[1] / b3[2]), 1e-12, 1e-12)


def test_x3_x4_g_x_and_g_x_matrix_against_finite_differences() -> None:
    """Along Phi(t) = Phi0 + Phi' t + Phi'' t^2/2, u0(t) likewise: x'' = u0 f_x; differentiate numerically."""
    h = 1e-4
    for s in _states(21):
        p0 = np.array([s["phi"], s["theta"], s["psi"]])
        d, dd = np.array(s["erates"]), np.array(s["eaccel"])
        u, du, ddu = s["u0"], s["du0"], s["ddu0"]

        def acc(tau: float, p0=p0, d=d, dd=dd, u=u, du=du, ddu=ddu) -> np.ndarray:
            ph, th, ps = p0 + d * tau + 0.5 * dd * tau * tau
            uu = u + du * tau + 0.5 * ddu * tau * tau
            return np.array([uu * kin.f_x(ph, th, ps), uu * kin.f_y(ph, th, ps)])

        a_m, a_0, a_p = acc(-h), acc(0.0), acc(h)
        jerk_fd = (a_p - a_m) / (2 * h)
        snap_fd = (a_p - 2 * a_0 + a_m) / (h * h)
        (xdd, ydd), jerk = kin.position_derivatives(*p0, tuple(d), u, du)
        _close((xdd, ydd), a_0, 1e-13, 1e-13)
        _close(jerk, jerk_fd, 1e-6, 1e-5)
        gvec = np.array(kin.g_x_vector(*p0, tuple(d), u, du, ddu, dd[2]))
        gmat = np.array(kin.g_x_matrix(*p0, u))
        scale = 1.0 + np.max(np.abs(snap_fd))
        _close(gvec + gmat @ dd[:2], snap_fd, 0, 2e-5 * scale)
        _close(np.linalg.det(gmat), kin.det_g_x_matrix(s["phi"], s["theta"], u), 1e-9, 0)


def test_paper_printed_gamma_dot_x1_is_a_typo() -> None:
    """The paper prints dGamma_x1 with 2 phi' sec(phi) tan(phi) ...; the derivative has sec^2(phi)."""
    phi, theta, psi = 0.7, 0.3, 0.9
    printed = 2 * 1.0 / math.cos(phi) * math.tan(phi) / math.cos(theta) * math.sin(psi)
    ours = kin.gamma_x_dot(phi, theta, psi, (1.0, 0.0, 0.0))[0]
    assert ours == pytest.approx(printed / math.cos(phi), rel=1e-12)
    assert abs(ours - printed) > 0.1


def test_paper_printed_det_gx_is_wrong_by_a_factor_u0() -> None:
    phi, theta, u0 = 0.2, -0.3, 7.0
    printed = u0 / (math.cos(theta) ** 3 * math.cos(phi) ** 2)
    assert kin.det_g_x_matrix(phi, theta, u0) == pytest.approx(printed * u0, rel=1e-12)


def test_thrust_u0_round_trip_and_bad_convention() -> None:
    for s in _states(3, 50):
        thrust = kin.thrust_from_u0(s["u0"], s["phi"], s["theta"], MASS)
        assert kin.u0_from_thrust(thrust, s["phi"], s["theta"], MASS) == pytest.approx(s["u0"], rel=1e-13)
    with pytest.raises(ValueError, match="unknown kinematics convention"):
        kin.euler_rate_matrix(0.0, 0.0, "xyz")  # type: ignore[arg-type]


@pytest.mark.parametrize("conv", ["zyx", "as-printed"])
def test_torque_from_ubar_inverts_the_input_transformation(conv: str) -> None:
    for s in _states(8):
        ph, th = s["phi"], s["theta"]
        ubar = kin.input_transformation(ph, th, s["rates"], s["torque"], J, conv)
        _close(kin.torque_from_ubar(ph, th, s["rates"], ubar, J, conv), s["torque"], 1e-9, 1e-13)


# --- against the simulated quaternion rigid body (zyx) -----------------------------------


def _rb_positions_and_euler(s: dict, offsets: list[float], substeps: int = 8):
    """Run sim_vehicle's RigidBody (NED/FRD) from the model-frame state ``s`` for each time offset.

    Returns model-frame positions and Euler angles (psi unwrapped around the start).
    """
    e_ned = euler_ned_to_model((s["phi"], s["theta"], s["psi"]))  # the map is an involution
    rates_frd = rates_frd_to_model(s["rates"])
    torque_frd = torque_model_to_frd(s["torque"])
    out_pos, out_eul = [], []
    for tau in offsets:
        rb = RigidBody(
            MASS, J, G, RigidBodyState((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), euler_zyx_to_quat(*e_ned), rates_frd)
        )
        for _ in range(substeps if tau != 0.0 else 0):
            rb.step(tau / substeps, s["thrust"], torque_frd)
        st = rb.state
        eul = euler_ned_to_model(quat_to_euler_zyx(st.quat_frd_to_ned))
        psi = s["psi"] + math.remainder(eul[2] - s["psi"], 2 * math.pi)
        out_pos.append(ned_to_model(st.position_ned_m))
        out_eul.append((eul[0], eul[1], psi))
    return np.array(out_pos), np.array(out_eul)


def test_euler_rates_and_input_transformation_match_the_rigid_body() -> None:
    """Phi' = M Lambda and Phi'' = ubar(torque) equal the Euler-angle derivatives of the simulated body."""
    h = 1e-3
    offsets = [-2 * h, -h, 0.0, h, 2 * h]
    for s in _states(31):
        _, eul = _rb_positions_and_euler(s, offsets)
        d1 = (eul[0] - 8 * eul[1] + 8 * eul[3] - eul[4]) / (12 * h)
        d2 = (-eul[0] + 16 * eul[1] - 30 * eul[2] + 16 * eul[3] - eul[4]) / (12 * h * h)
        _close(kin.euler_rates(s["phi"], s["theta"], s["rates"]), d1, 1e-7, 1e-7)
        ubar = kin.input_transformation(s["phi"], s["theta"], s["rates"], s["torque"], J)
        _close(ubar, d2, 1e-6, 1e-5)


def test_x4_equals_g_x_plus_g_x_matrix_u2_on_the_rigid_body() -> None:
    """x'''' of the simulated body (constant thrust and torque) = g_X + G_X u2 with u1, u2 from ubar.

    u0 = (T/m) b3_z and its derivatives come from the rotation itself (b3' = R (w x e3),
    b3'' = R (w x (w x e3) + w' x e3)), independently of the Euler-angle closed forms.
    """
    h = 4e-3
    offsets = [k * h for k in range(-4, 5)]
    stencil = np.array([7, -96, 676, -1952, 2730, -1952, 676, -96, 7]) / (240 * h**4)
    for s in _states(41, 60):
        pos, _ = _rb_positions_and_euler(s, offsets, substeps=16)
        x4_fd = stencil @ pos[:, :2]
        ph, th, ps = s["phi"], s["theta"], s["psi"]
        # model-frame rotation and body-rate kinematics
        q = euler_zyx_to_quat(ph, th, ps)
        w = np.array(s["rates"])
        jv = np.array(J)
        wdot = (np.array(s["torque"]) - np.cross(w, jv * w)) / jv
        e3 = np.array([0.0, 0.0, 1.0])
        b3_d = quat_rotate(q, tuple(np.cross(w, e3)))
        b3_dd = quat_rotate(q, tuple(np.cross(w, np.cross(w, e3)) + np.cross(wdot, e3)))
        b3 = quat_rotate(q, (0.0, 0.0, 1.0))
        k = s["thrust"] / MASS
        u0, du0, ddu0 = k * b3[2], k * b3_d[2], k * b3_dd[2]
        assert u0 == pytest.approx(kin.u0_from_thrust(s["thrust"], ph, th, MASS), rel=1e-12)
        d = kin.euler_rates(ph, th, s["rates"])
        ubar = kin.input_transformation(ph, th, s["rates"], s["torque"], J)
        gvec = np.array(kin.g_x_vector(ph, th, ps, d, u0, du0, ddu0, ubar[2]))
        gmat = np.array(kin.g_x_matrix(ph, th, ps, u0))
        model = gvec + gmat @ np.array(ubar[:2])
        # exact acceleration too: x'' = u0 f_x
        scale = 1.0 + np.max(np.abs(model))
        _close(model, x4_fd, 0, 1e-4 * scale)


# --- the paper's printed (a2)-(a3), integrated as printed ---------------------------------


def _printed_rhs(y: np.ndarray, torque: np.ndarray) -> np.ndarray:
    """(a2) exactly as printed, (a3) Euler's equations; y = (phi, theta, psi, p, q, r)."""
    ph, th, _, p, q, r = y
    jx, jy, jz = J
    return np.array(
        [
            p + q * math.sin(ph) * math.tan(th) - r * math.cos(ph) * math.tan(th),
            q * math.cos(ph) + r * math.sin(ph),
            -q * math.sin(ph) / math.cos(th) + r * math.cos(ph) / math.cos(th),
            (jy - jz) / jx * q * r + torque[0] / jx,
            (jz - jx) / jy * p * r + torque[1] / jy,
            (jx - jy) / jz * p * q + torque[2] / jz,
        ]
    )


def _rk4(y: np.ndarray, dt: float, torque: np.ndarray, n: int) -> np.ndarray:
    h = dt / n
    for _ in range(n):
        k1 = _printed_rhs(y, torque)
        k2 = _printed_rhs(y + 0.5 * h * k1, torque)
        k3 = _printed_rhs(y + 0.5 * h * k2, torque)
        k4 = _printed_rhs(y + h * k3, torque)
        y = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return y


def test_as_printed_convention_matches_the_printed_equations() -> None:
    h = 1e-3
    for s in _states(51, 100):
        y0 = np.array([s["phi"], s["theta"], s["psi"], *s["rates"]])
        tq = np.array(s["torque"])
        ys = [_rk4(y0, k * h, tq, 4) if k else y0 for k in (-2, -1, 0, 1, 2)]
        eul = np.array([y[:3] for y in ys])
        d1 = (eul[0] - 8 * eul[1] + 8 * eul[3] - eul[4]) / (12 * h)
        d2 = (-eul[0] + 16 * eul[1] - 30 * eul[2] + 16 * eul[3] - eul[4]) / (12 * h * h)
        _close(kin.euler_rates(s["phi"], s["theta"], s["rates"], "as-printed"), d1, 1e-7, 1e-7)
        ubar = kin.input_transformation(s["phi"], s["theta"], s["rates"], s["torque"], J, "as-printed")
        _close(ubar, d2, 1e-6, 1e-5)
        # ... and it is not the physical convention
        assert not np.allclose(
            kin.input_transformation(s["phi"], s["theta"], s["rates"], s["torque"], J),
            d2,
            rtol=1e-3,
            atol=1e-3,
        )
