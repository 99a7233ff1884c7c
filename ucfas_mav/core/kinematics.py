"""Closed forms of the paper's UC-FAS quadrotor model, in the paper's z-up model frame.

Model frame (see :mod:`ucfas_mav.core.frames`): world x, y, z with z up; body z along the
thrust; ``Phi = (phi, theta, psi)`` the Z-Y-X Euler angles of the body [rad];
``Lambda = (p, q, r)`` the body rates [rad/s]; torques about the body axes [N m];
``u0 = (T/m) cos(phi) cos(theta)`` [m/s^2]. Model (a1)-(a3) and the UC-FAS form::

    z'' = u0 - g
    x'' = u0 f_x(Phi),  y'' = u0 f_y(Phi)
    x''' = u0' f_x + u0 Gamma_x Phi'                    (Gamma_x = grad f_x)
    X'''' = g_X + G_X u2,  u2 = (ubar_1, ubar_2),  u1 = ubar_3
    g_X = u0'' f + (2 u0' Gamma + u0 Gamma') Phi' + u0 Gamma_3 u1   (per axis)
    G_X = u0 [[Gamma_x1, Gamma_x2], [Gamma_y1, Gamma_y2]],  det G_X = u0^2 / (cos^3(theta) cos^2(phi))
    Phi' = M(phi, theta) Lambda
    Phi'' = ubar = Mdot M^-1 Phi' + M (Lring + uring),  Lring_i = (J_j - J_k)/J_i ..., uring = tau / J

The paper prints several of these with typos (Gamma-dot entries, det G_X); the forms
here are derived afresh and tested against sympy and finite differences.

Two Euler-rate conventions (``M``):

* ``"zyx"`` (default, physical): the Z-Y-X map matching the thrust direction of (a1) and
  MAVLink's ATTITUDE angles (s = sin, c = cos, t = tan)::

      M = [[1, s(phi) t(theta), c(phi) t(theta)],
           [0, c(phi),         -s(phi)],
           [0, s(phi)/c(theta), c(phi)/c(theta)]]

* ``"as-printed"``: the matrix printed in the paper's (a2) (that of the X-Y-Z sequence)::

      M = [[1, s(phi) t(theta), -c(phi) t(theta)],
           [0, c(phi),           s(phi)],
           [0, -s(phi)/c(theta), c(phi)/c(theta)]]

  Only for reproducing the paper's equations; it does not describe a physical body
  whose thrust follows (a1).

All functions take and return plain floats / tuples (no numpy): they are cheap and
exact to the last bit across calls.
"""

from __future__ import annotations

import math
from typing import Literal

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]
Mat2 = tuple[Vec2, Vec2]
Mat3 = tuple[Vec3, Vec3, Vec3]
Convention = Literal["zyx", "as-printed"]
CONVENTIONS: tuple[str, ...] = ("zyx", "as-printed")

__all__ = [
    "CONVENTIONS",
    "Convention",
    "body_rates",
    "det_g_x_matrix",
    "euler_accel",
    "euler_rate_matrix",
    "euler_rate_matrix_dot",
    "euler_rate_matrix_inv",
    "euler_rates",
    "f_x",
    "f_y",
    "g_x_matrix",
    "g_x_vector",
    "gamma_x",
    "gamma_x_dot",
    "gamma_y",
    "gamma_y_dot",
    "hessian_f_x",
    "hessian_f_y",
    "input_transformation",
    "lring",
    "position_derivatives",
    "thrust_from_u0",
    "torque_from_ubar",
    "u0_from_thrust",
]


def _check(convention: str) -> bool:
    """True for "as-printed", False for "zyx"; anything else is a ValueError."""
    if convention == "zyx":
        return False
    if convention == "as-printed":
        return True
    raise ValueError(f"unknown kinematics convention {convention!r}; use 'zyx' or 'as-printed'")


# --- Euler kinematics: M, M^-1, M-dot -------------------------------------------------


def euler_rate_matrix(phi: float, theta: float, convention: Convention = "zyx") -> Mat3:
    """``M(phi, theta)`` with ``Phi' = M Lambda`` (Euler rates [rad/s] from body rates [rad/s])."""
    sp, cp = math.sin(phi), math.cos(phi)
    ct, tt = math.cos(theta), math.tan(theta)
    if _check(convention):
        return ((1.0, sp * tt, -cp * tt), (0.0, cp, sp), (0.0, -sp / ct, cp / ct))
    return ((1.0, sp * tt, cp * tt), (0.0, cp, -sp), (0.0, sp / ct, cp / ct))


def euler_rate_matrix_inv(phi: float, theta: float, convention: Convention = "zyx") -> Mat3:
    """``M^-1(phi, theta)`` with ``Lambda = M^-1 Phi'``."""
    sp, cp = math.sin(phi), math.cos(phi)
    st, ct = math.sin(theta), math.cos(theta)
    if _check(convention):
        return ((1.0, 0.0, st), (0.0, cp, -sp * ct), (0.0, sp, cp * ct))
    return ((1.0, 0.0, -st), (0.0, cp, sp * ct), (0.0, -sp, cp * ct))


def euler_rate_matrix_dot(
    phi: float, theta: float, phi_dot: float, theta_dot: float, convention: Convention = "zyx"
) -> Mat3:
    """``dM/dt = phi' dM/dphi + theta' dM/dtheta`` [1/s]."""
    sp, cp = math.sin(phi), math.cos(phi)
    ct, tt = math.cos(theta), math.tan(theta)
    sec = 1.0 / ct
    sec2 = sec * sec
    a, b = phi_dot, theta_dot
    if _check(convention):
        return (
            (0.0, a * cp * tt + b * sp * sec2, a * sp * tt - b * cp * sec2),
            (0.0, -a * sp, a * cp),
            (0.0, -a * cp * sec - b * sp * sec * tt, -a * sp * sec + b * cp * sec * tt),
        )
    return (
        (0.0, a * cp * tt + b * sp * sec2, -a * sp * tt + b * cp * sec2),
        (0.0, -a * sp, -a * cp),
        (0.0, a * cp * sec + b * sp * sec * tt, -a * sp * sec + b * cp * sec * tt),
    )


def _mv(m: Mat3, v: Vec3) -> Vec3:
    return (
        m[0][0] * v[0] + m[0][1] * v[1] + m[0][2] * v[2],
        m[1][0] * v[0] + m[1][1] * v[1] + m[1][2] * v[2],
        m[2][0] * v[0] + m[2][1] * v[1] + m[2][2] * v[2],
    )


def euler_rates(phi: float, theta: float, rates: Vec3, convention: Convention = "zyx") -> Vec3:
    """``Phi' = M Lambda``: Euler-angle rates [rad/s] from model-frame body rates [rad/s]."""
    return _mv(euler_rate_matrix(phi, theta, convention), rates)


def body_rates(phi: float, theta: float, euler_rates_radps: Vec3, convention: Convention = "zyx") -> Vec3:
    """``Lambda = M^-1 Phi'``: model-frame body rates [rad/s] from Euler-angle rates [rad/s]."""
    return _mv(euler_rate_matrix_inv(phi, theta, convention), euler_rates_radps)


def lring(rates: Vec3, inertia_kgm2: Vec3) -> Vec3:
    """``Lring`` = ((Jy-Jz)/Jx q r, (Jz-Jx)/Jy p r, (Jx-Jy)/Jz p q): gyroscopic acceleration [rad/s^2]."""
    p, q, r = rates
    jx, jy, jz = inertia_kgm2
    return ((jy - jz) / jx * q * r, (jz - jx) / jy * p * r, (jx - jy) / jz * p * q)


def input_transformation(
    phi: float, theta: float, rates: Vec3, torque_nm: Vec3, inertia_kgm2: Vec3, convention: Convention = "zyx"
) -> Vec3:
    """``ubar = Mdot M^-1 Phi' + M (Lring + uring)`` = ``Phi''`` [rad/s^2].

    Args:
        phi, theta: roll, pitch [rad] (model frame).
        rates: model-frame body rates ``Lambda`` [rad/s].
        torque_nm: model-frame body torques [N m].
        inertia_kgm2: principal inertia (Jx, Jy, Jz) [kg m^2].
    """
    phid, thetad, _ = euler_rates(phi, theta, rates, convention)
    mdot = euler_rate_matrix_dot(phi, theta, phid, thetad, convention)
    m = euler_rate_matrix(phi, theta, convention)
    lr = lring(rates, inertia_kgm2)
    jx, jy, jz = inertia_kgm2
    acc = (lr[0] + torque_nm[0] / jx, lr[1] + torque_nm[1] / jy, lr[2] + torque_nm[2] / jz)
    a = _mv(mdot, rates)  # Mdot M^-1 Phi' = Mdot Lambda
    b = _mv(m, acc)
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def euler_accel(
    phi: float, theta: float, rates: Vec3, torque_nm: Vec3, inertia_kgm2: Vec3, convention: Convention = "zyx"
) -> Vec3:
    """``Phi''`` [rad/s^2] of the model (a2)-(a3) under a torque: same as :func:`input_transformation`."""
    return input_transformation(phi, theta, rates, torque_nm, inertia_kgm2, convention)


def torque_from_ubar(
    phi: float, theta: float, rates: Vec3, ubar: Vec3, inertia_kgm2: Vec3, convention: Convention = "zyx"
) -> Vec3:
    """Inverse input transformation: model-frame torques [N m] giving ``Phi'' = ubar``.

    ``tau = J (M^-1 (ubar - Mdot M^-1 Phi') - Lring)``.
    """
    phid, thetad, _ = euler_rates(phi, theta, rates, convention)
    mdot = euler_rate_matrix_dot(phi, theta, phid, thetad, convention)
    a = _mv(mdot, rates)
    w = (ubar[0] - a[0], ubar[1] - a[1], ubar[2] - a[2])
    acc = _mv(euler_rate_matrix_inv(phi, theta, convention), w)
    lr = lring(rates, inertia_kgm2)
    jx, jy, jz = inertia_kgm2
    return (jx * (acc[0] - lr[0]), jy * (acc[1] - lr[1]), jz * (acc[2] - lr[2]))


# --- thrust <-> u0 --------------------------------------------------------------------


def u0_from_thrust(thrust_n: float, phi: float, theta: float, mass_kg: float) -> float:
    """``u0 = (T/m) cos(phi) cos(theta)`` [m/s^2]."""
    return thrust_n / mass_kg * math.cos(phi) * math.cos(theta)


def thrust_from_u0(u0: float, phi: float, theta: float, mass_kg: float) -> float:
    """``T = m u0 / (cos(phi) cos(theta))`` [N]."""
    return mass_kg * u0 / (math.cos(phi) * math.cos(theta))


# --- translational UC-FAS terms ---------------------------------------------------------


def f_x(phi: float, theta: float, psi: float) -> float:
    """``f_x = tan(theta) cos(psi) + tan(phi) sec(theta) sin(psi)`` (``x'' = u0 f_x``)."""
    return math.tan(theta) * math.cos(psi) + math.tan(phi) / math.cos(theta) * math.sin(psi)


def f_y(phi: float, theta: float, psi: float) -> float:
    """``f_y = tan(theta) sin(psi) - tan(phi) sec(theta) cos(psi)`` (``y'' = u0 f_y``)."""
    return math.tan(theta) * math.sin(psi) - math.tan(phi) / math.cos(theta) * math.cos(psi)


def gamma_x(phi: float, theta: float, psi: float) -> Vec3:
    """``Gamma_x = (df_x/dphi, df_x/dtheta, df_x/dpsi)``."""
    tp, sec_p = math.tan(phi), 1.0 / math.cos(phi)
    tt, sec_t = math.tan(theta), 1.0 / math.cos(theta)
    s, c = math.sin(psi), math.cos(psi)
    return (
        sec_p * sec_p * sec_t * s,
        sec_t * sec_t * c + tp * sec_t * tt * s,
        -tt * s + tp * sec_t * c,
    )


def gamma_y(phi: float, theta: float, psi: float) -> Vec3:
    """``Gamma_y = (df_y/dphi, df_y/dtheta, df_y/dpsi)``."""
    tp, sec_p = math.tan(phi), 1.0 / math.cos(phi)
    tt, sec_t = math.tan(theta), 1.0 / math.cos(theta)
    s, c = math.sin(psi), math.cos(psi)
    return (
        -sec_p * sec_p * sec_t * c,
        sec_t * sec_t * s - tp * sec_t * tt * c,
        tt * c + tp * sec_t * s,
    )


def hessian_f_x(phi: float, theta: float, psi: float) -> Mat3:
    """Hessian of ``f_x`` in (phi, theta, psi) (symmetric)."""
    tp, sec_p = math.tan(phi), 1.0 / math.cos(phi)
    tt, sec_t = math.tan(theta), 1.0 / math.cos(theta)
    s, c = math.sin(psi), math.cos(psi)
    sp2 = sec_p * sec_p
    st2 = sec_t * sec_t
    h_pp = 2.0 * sp2 * tp * sec_t * s
    h_pt = sp2 * sec_t * tt * s
    h_ps = sp2 * sec_t * c
    h_tt = 2.0 * st2 * tt * c + tp * sec_t * (tt * tt + st2) * s
    h_ts = -st2 * s + tp * sec_t * tt * c
    h_ss = -tt * c - tp * sec_t * s
    return ((h_pp, h_pt, h_ps), (h_pt, h_tt, h_ts), (h_ps, h_ts, h_ss))


def hessian_f_y(phi: float, theta: float, psi: float) -> Mat3:
    """Hessian of ``f_y`` in (phi, theta, psi) (symmetric)."""
    tp, sec_p = math.tan(phi), 1.0 / math.cos(phi)
    tt, sec_t = math.tan(theta), 1.0 / math.cos(theta)
    s, c = math.sin(psi), math.cos(psi)
    sp2 = sec_p * sec_p
    st2 = sec_t * sec_t
    h_pp = -2.0 * sp2 * tp * sec_t * c
    h_pt = -sp2 * sec_t * tt * c
    h_ps = sp2 * sec_t * s
    h_tt = 2.0 * st2 * tt * s - tp * sec_t * (tt * tt + st2) * c
    h_ts = st2 * c + tp * sec_t * tt * s
    h_ss = -tt * s + tp * sec_t * c
    return ((h_pp, h_pt, h_ps), (h_pt, h_tt, h_ts), (h_ps, h_ts, h_ss))


def gamma_x_dot(phi: float, theta: float, psi: float, euler_rates_radps: Vec3) -> Vec3:
    """``d Gamma_x / dt = Hessian(f_x) Phi'`` [1/s] (the paper's printed entries have typos)."""
    return _mv(hessian_f_x(phi, theta, psi), euler_rates_radps)


def gamma_y_dot(phi: float, theta: float, psi: float, euler_rates_radps: Vec3) -> Vec3:
    """``d Gamma_y / dt = Hessian(f_y) Phi'`` [1/s]."""
    return _mv(hessian_f_y(phi, theta, psi), euler_rates_radps)


def _dot3(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def position_derivatives(
    phi: float, theta: float, psi: float, euler_rates_radps: Vec3, u0: float, u0_dot: float
) -> tuple[Vec2, Vec2]:
    """Model-predicted ``((x'', y''), (x''', y'''))`` [m/s^2, m/s^3] from attitude, ``u0``, ``u0'``."""
    fx, fy = f_x(phi, theta, psi), f_y(phi, theta, psi)
    gx, gy = gamma_x(phi, theta, psi), gamma_y(phi, theta, psi)
    return (
        (u0 * fx, u0 * fy),
        (u0_dot * fx + u0 * _dot3(gx, euler_rates_radps), u0_dot * fy + u0 * _dot3(gy, euler_rates_radps)),
    )


def g_x_vector(
    phi: float, theta: float, psi: float, euler_rates_radps: Vec3,
    u0: float, u0_dot: float, u0_ddot: float, u1: float,
) -> Vec2:
    """``g_X = (g_x, g_y)`` [m/s^4]: the part of ``X''''`` not multiplied by ``u2``.

    ``g_x = u0'' f_x + (2 u0' Gamma_x + u0 Gamma_x') Phi' + u0 Gamma_x3 u1`` (y alike).
    """
    d = euler_rates_radps
    out = []
    for f, gam, gdot in (
        (f_x(phi, theta, psi), gamma_x(phi, theta, psi), gamma_x_dot(phi, theta, psi, d)),
        (f_y(phi, theta, psi), gamma_y(phi, theta, psi), gamma_y_dot(phi, theta, psi, d)),
    ):
        out.append(u0_ddot * f + 2.0 * u0_dot * _dot3(gam, d) + u0 * _dot3(gdot, d) + u0 * gam[2] * u1)
    return (out[0], out[1])


def g_x_matrix(phi: float, theta: float, psi: float, u0: float) -> Mat2:
    """``G_X = u0 [[Gamma_x1, Gamma_x2], [Gamma_y1, Gamma_y2]]`` [m/rad]: ``X''''`` per unit ``u2``."""
    gx, gy = gamma_x(phi, theta, psi), gamma_y(phi, theta, psi)
    return ((u0 * gx[0], u0 * gx[1]), (u0 * gy[0], u0 * gy[1]))


def det_g_x_matrix(phi: float, theta: float, u0: float) -> float:
    """``det G_X = u0^2 / (cos^3(theta) cos^2(phi))`` (the paper prints u0 instead of u0^2)."""
    ct, cp = math.cos(theta), math.cos(phi)
    return u0 * u0 / (ct * ct * ct * cp * cp)
