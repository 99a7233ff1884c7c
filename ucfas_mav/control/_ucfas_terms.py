"""The UC-FAS law's closed-form terms, written once for one vehicle and for N.

Each function is plain elementwise arithmetic (``+ - * / %``), so it takes floats (the
controller's hot path, :meth:`ucfas_mav.control.ucfas.UCFASController.compute`) or numpy
arrays of one shape (the batched law, :class:`ucfas_mav.feasibility.batch.BatchUCFAS`) and
gives the same numbers either way, operation for operation. Everything is in the paper's
model frame (world z up, body z along thrust): angles [rad], rates [rad/s], positions [m],
velocities [m/s], accelerations [m/s^2] and their derivatives, torques [N m], thrust [N].

Private: the arguments are positional and unchecked; the callers have checked finiteness
and the attitude domain. Derivations in the controller's module docstring and
tests/test_ucfas_terms.py (each term against :mod:`ucfas_mav.core.kinematics`, whose closed forms are
checked against sympy and finite differences).
"""

from __future__ import annotations

import math
from typing import Any

_PI = math.pi
_TWO_PI = 2.0 * math.pi

# float or numpy array (elementwise)
_F = Any


def model_frame_terms(
    p: _F, q: _F, r: _F, sp: _F, cp: _F, st: _F, ct: _F, printed: bool,
    px: _F, py: _F, pz: _F, vx: _F, vy: _F, vz: _F, psi: _F,
    rx: _F, ry: _F, rz: _F, rvx: _F, rvy: _F, rvz: _F, ryaw: _F, ryawd: _F,
) -> tuple[_F, _F, _F, _F, _F, _F, _F, _F, _F, _F, _F, _F, _F, _F, _F, _F, _F, _F]:
    """Euler rates ``Phi' = M Lambda``, ``Mdot Lambda`` and the tracking errors, in the model frame.

    (One function, not two: on the controller's hot path every call costs about 1 % of a step.)

    Args:
        p, q, r: model-frame body rates [rad/s].
        sp, cp, st, ct: sin and cos of roll and pitch (model frame).
        printed: the paper's kinematics as printed (``kinematics="as-printed"``) instead of
            the Z-Y-X one.
        px, py, pz, vx, vy, vz: NED position [m] and velocity [m/s].
        psi: model-frame yaw [rad] (``psi_m = -yaw_ned``).
        rx, ry, rz, rvx, rvy, rvz: NED reference position [m] and velocity [m/s].
        ryaw, ryawd: NED reference yaw [rad] and yaw rate [rad/s].

    Returns:
        ``(sec_t, tan_t, sec_p, tan_p, phi', theta', psi', (Mdot Lambda)_1..3, ex, ey, ez, ex',
        ey', ez', e_psi, e_psi')``: ``y`` and ``z`` errors change sign to the model frame,
        ``e_psi`` is wrapped to [-pi, pi).
    """
    sec_t = 1.0 / ct
    tt = st * sec_t
    sec_p = 1.0 / cp
    tp = sp * sec_p
    if printed:
        phid = p + tt * (sp * q - cp * r)
        thd = cp * q + sp * r
        psid = (cp * r - sp * q) * sec_t
        md1 = phid * tt * thd - thd * sec_t * psid
        md2 = phid * ct * psid
        md3 = -phid * thd * sec_t + thd * tt * psid
    else:
        phid = p + tt * (sp * q + cp * r)
        thd = cp * q - sp * r
        psid = (sp * q + cp * r) * sec_t
        md1 = phid * tt * thd + thd * sec_t * psid
        md2 = -phid * ct * psid
        md3 = phid * thd * sec_t + thd * tt * psid
    ex = px - rx
    ey = ry - py
    ez = rz - pz
    exd = vx - rvx
    eyd = rvy - vy
    ezd = rvz - vz
    epsi = (psi + ryaw + _PI) % _TWO_PI - _PI  # psi_m - psi*_m, psi*_m = -yaw_ned
    epsid = psid + ryawd
    return sec_t, tt, sec_p, tp, phid, thd, psid, md1, md2, md3, ex, ey, ez, exd, eyd, ezd, epsi, epsid


def heading_frame_terms(
    sec_t: _F, tt: _F, sec_p: _F, tp: _F, phid: _F, thd: _F, psid: _F,
    u0: _F, u0d: _F, u0dd: _F, u1: _F, cs: _F, ss: _F,
) -> tuple[_F, _F, _F, _F, _F, _F, _F, _F, _F]:
    """The model's horizontal acceleration, jerk and the snap's drift terms.

    Every x/y pair of the model is ``(U cos(psi) + W sin(psi), U sin(psi) - W cos(psi))``
    with psi-free ``U, W``: ``f = (tan(theta), tan(phi) sec(theta))``, ``Gamma Phi' = (GU, GW)``,
    ``Phi'^T Hessian(f) Phi' = (QU, QW)``, and ``G_X = u0 R [[0, sec^2(theta)], [A,
    t_ps tan(theta)]]`` with ``R = [[c_psi, s_psi], [s_psi, -c_psi]] = R^-1`` and
    ``A = sec^2(phi) sec(theta)``.

    Args:
        sec_t, tt, sec_p, tp, phid, thd, psid: from :func:`model_frame_terms`.
        u0, u0d, u0dd: the vertical virtual input [m/s^2] and its derivatives.
        u1: the yaw virtual input [rad/s^2].
        cs, ss: cos and sin of the model-frame yaw.

    Returns:
        ``(sec^2(theta), A, t_ps, d_U, d_W, x'', y'', x''', y''')``, where ``(d_U, d_W)`` is the
        part of the snap that does not depend on ``u2``.
    """
    sec_t2 = sec_t * sec_t
    big_a = sec_p * sec_p * sec_t
    tps = tp * sec_t  # tan(phi) sec(theta)
    a, b, c = phid, thd, psid
    bb = b * b
    g_u = sec_t2 * b + tps * c
    g_w = big_a * a + tps * tt * b - tt * c
    q_u = 2.0 * big_a * a * c + tt * (2.0 * (sec_t2 * bb + tps * b * c) - c * c)
    q_w = (big_a * a * (2.0 * (tp * a + tt * b)) + tps * ((tt * tt + sec_t2) * bb - c * c)
           - 2.0 * sec_t2 * b * c)
    j_u = u0d * tt + u0 * g_u
    j_w = u0d * tps + u0 * g_w
    d_u = u0dd * tt + 2.0 * u0d * g_u + u0 * (q_u + tps * u1)
    d_w = u0dd * tps + 2.0 * u0d * g_w + u0 * (q_w - tt * u1)
    xdd = u0 * (tt * cs + tps * ss)
    ydd = u0 * (tt * ss - tps * cs)
    xddd = j_u * cs + j_w * ss
    yddd = j_u * ss - j_w * cs
    return sec_t2, big_a, tps, d_u, d_w, xdd, ydd, xddd, yddd


def input_inversion(
    wx: _F, wy: _F, cs: _F, ss: _F, d_u: _F, d_w: _F, u0: _F, u1: _F,
    sec_t2: _F, big_a: _F, tps: _F, tt: _F, md1: _F, md2: _F, md3: _F,
    sp: _F, cp: _F, st: _F, ct: _F, p: _F, q: _F, r: _F,
    jx: _F, jy: _F, jz: _F, mass: _F, printed: bool,
) -> tuple[_F, _F, _F, _F, _F, _F, _F]:
    """``u2 = G_X^-1 (w - g_X)``, then the torques and thrust of ``(u2, u1)``.

    The inverse input transformation is ``tau = J (M^-1 (ubar - Mdot Lambda) - Lring)``.

    Args:
        wx, wy: the commanded horizontal snap terms [m/s^4] (model frame).
        cs, ss, d_u, d_w, sec_t2, big_a, tps: from :func:`heading_frame_terms`.
        u0, u1: the vertical [m/s^2] and yaw [rad/s^2] virtual inputs.
        tt, md1, md2, md3: from :func:`model_frame_terms`.
        sp, cp, st, ct: sin and cos of roll and pitch.
        p, q, r: model-frame body rates [rad/s].
        jx, jy, jz: principal inertia [kg m^2]; mass [kg].
        printed: as :func:`model_frame_terms`.

    Returns:
        ``(u2_1, u2_2, det Gamma, tau_x, tau_y, tau_z, thrust)``: roll and pitch virtual
        inputs [rad/s^2], ``det [[gx1, gx2], [gy1, gy2]] = sec^2(phi) sec^3(theta)``, the
        model-frame torques [N m] and the collective thrust [N], all unsaturated.
    """
    w_u = wx * cs + wy * ss - d_u
    w_w = wx * ss - wy * cs - d_w
    u2b = w_u / (u0 * sec_t2)
    u2a = (w_w / u0 - tps * tt * u2b) / big_a
    det_gam = sec_t2 * big_a
    w1 = u2a - md1
    w2 = u2b - md2
    w3 = u1 - md3
    if printed:
        acc1 = w1 + st * w3
        acc2 = cp * w2 - sp * ct * w3
        acc3 = sp * w2 + cp * ct * w3
    else:
        acc1 = w1 - st * w3
        acc2 = cp * w2 + sp * ct * w3
        acc3 = cp * ct * w3 - sp * w2
    tau_x = jx * acc1 - (jy - jz) * q * r
    tau_y = jy * acc2 - (jz - jx) * p * r
    tau_z = jz * acc3 - (jx - jy) * p * q
    thrust = mass * u0 / (cp * ct)
    return u2a, u2b, det_gam, tau_x, tau_y, tau_z, thrust
