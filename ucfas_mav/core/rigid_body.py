"""Rigid-body quadrotor dynamics in NED/FRD with quaternion attitude, fixed-step RK4.

State (all SI):

* ``position_ned_m``: centre of mass in NED [m].
* ``velocity_ned_mps``: velocity in NED [m/s].
* ``quat_frd_to_ned``: unit quaternion (w, x, y, z) rotating FRD vectors into NED.
* ``rates_frd_radps``: body angular rates (p, q, r) in FRD [rad/s].

Inputs held constant over a step: collective thrust along body -z [N], body torques in
FRD [N m], and an external force in NED [N] (drag, wind, ground reaction).

Written with plain floats rather than numpy: one RK4 step costs a few microseconds,
which is what lets the lockstep vehicle and the in-process simulation run many times
faster than real time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from ucfas_mav.core.frames import quat_to_euler_zyx
from ucfas_mav.core.types import VehicleState

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
_ZERO: Vec3 = (0.0, 0.0, 0.0)


@dataclass(slots=True)
class RigidBodyState:
    """Mutable snapshot of the rigid body (see module docstring for frames and units)."""

    position_ned_m: Vec3
    velocity_ned_mps: Vec3
    quat_frd_to_ned: Quat
    rates_frd_radps: Vec3

    def vehicle_state(self, time_s: float) -> VehicleState:
        """This state as a controller takes it at ``time_s`` [s]: the attitude as Z-Y-X Euler angles [rad]."""
        return VehicleState(
            time_s,
            self.position_ned_m,
            self.velocity_ned_mps,
            quat_to_euler_zyx(self.quat_frd_to_ned),
            self.rates_frd_radps,
        )


class RigidBody:
    """A 6-DOF rigid body under thrust, torque, gravity and an external force.

    Args:
        mass_kg: mass [kg].
        inertia_kgm2: principal inertia (Jx, Jy, Jz) about FRD axes [kg m^2].
        gravity_mps2: gravity along NED +z [m/s^2].
        state: initial state; default at rest, level, at the NED origin.
    """

    __slots__ = ("_g", "_jx", "_jy", "_jz", "_k", "_m", "state")

    def __init__(
        self,
        mass_kg: float,
        inertia_kgm2: Vec3,
        gravity_mps2: float = 9.81,
        state: RigidBodyState | None = None,
    ) -> None:
        self._m = float(mass_kg)
        self._jx, self._jy, self._jz = (float(j) for j in inertia_kgm2)
        self._g = float(gravity_mps2)
        self.state = state or RigidBodyState(_ZERO, _ZERO, (1.0, 0.0, 0.0, 0.0), _ZERO)
        jx, jy, jz = self._jx, self._jy, self._jz
        self._k = (1.0 / self._m, self._g, jx, jy, jz, jz - jy, jx - jz, jy - jx)

    def _derivative(
        self, s: tuple[float, ...], thrust: float, tx: float, ty: float, tz: float,
        fx: float, fy: float, fz: float,
    ) -> tuple[float, ...]:
        _, _, _, vx, vy, vz, qw, qx, qy, qz, p, q, r = s
        # Thrust along body -z, rotated to NED: R[:, 2] * (-T).
        inv_m = 1.0 / self._m
        ax = (-thrust * 2.0 * (qx * qz + qw * qy) + fx) * inv_m
        ay = (-thrust * 2.0 * (qy * qz - qw * qx) + fy) * inv_m
        az = (-thrust * (1.0 - 2.0 * (qx * qx + qy * qy)) + fz) * inv_m + self._g
        # q_dot = 0.5 q (x) (0, w)
        dqw = 0.5 * (-qx * p - qy * q - qz * r)
        dqx = 0.5 * (qw * p + qy * r - qz * q)
        dqy = 0.5 * (qw * q - qx * r + qz * p)
        dqz = 0.5 * (qw * r + qx * q - qy * p)
        jx, jy, jz = self._jx, self._jy, self._jz
        dp = (tx - (jz - jy) * q * r) / jx
        dq = (ty - (jx - jz) * p * r) / jy
        dr = (tz - (jy - jx) * p * q) / jz
        return (vx, vy, vz, ax, ay, az, dqw, dqx, dqy, dqz, dp, dq, dr)

    def step(
        self,
        dt_s: float,
        thrust_n: float,
        torque_frd_nm: Vec3,
        force_ned_n: Vec3 = _ZERO,
    ) -> RigidBodyState:
        """Advance the state by ``dt_s`` with inputs held constant; returns the new state
        (:func:`rk4_step`)."""
        st = self.state
        self.state = RigidBodyState(*rk4_step(
            st.position_ned_m, st.velocity_ned_mps, st.quat_frd_to_ned, st.rates_frd_radps,
            thrust_n, torque_frd_nm, force_ned_n, dt_s, self._k, math.sqrt,
        ))
        return self.state

    def angular_momentum_ned(self) -> Vec3:
        """Angular momentum R (J w) in NED [kg m^2/s] (conserved without torque)."""
        st = self.state
        p, q, r = st.rates_frd_radps
        hb = (self._jx * p, self._jy * q, self._jz * r)
        w, x, y, z = st.quat_frd_to_ned
        tx = 2.0 * (y * hb[2] - z * hb[1])
        ty = 2.0 * (z * hb[0] - x * hb[2])
        tz = 2.0 * (x * hb[1] - y * hb[0])
        return (
            hb[0] + w * tx + (y * tz - z * ty),
            hb[1] + w * ty + (z * tx - x * tz),
            hb[2] + w * tz + (x * ty - y * tx),
        )


def rk4_step(
    position: Any, velocity: Any, quat: Any, rates: Any, thrust: Any, torque: Any, force: Any,
    h: float, k: Any, sqrt: Callable[[Any], Any],
) -> tuple[tuple[Any, Any, Any], tuple[Any, Any, Any], tuple[Any, Any, Any, Any], tuple[Any, Any, Any]]:
    """One RK4 step of :meth:`RigidBody._derivative` over ``h`` [s], inputs held constant, the
    quaternion renormalised: (position NED [m], velocity NED [m/s], quaternion FRD->NED, rates
    FRD [rad/s]).

    The four stages are unrolled into local arithmetic (the same operations in the same order as
    the generic form, so bit-identical to it, about 3x faster). Every quantity may be a float or
    a numpy array of N vehicles (the batched simulation); ``sqrt`` is ``math.sqrt`` or
    ``np.sqrt`` to match. ``k``: (1/m, g, Jx, Jy, Jz, Jz - Jy, Jx - Jz, Jy - Jx) [SI].
    """
    x0, y0, z0 = position
    u0, v0, w0 = velocity
    a0, b0, c0, d0 = quat
    p0, q0, r0 = rates
    tx, ty, tz = torque
    fx, fy, fz = force
    inv_m, g, jx, jy, jz, jzy, jxz, jyx = k
    hh = 0.5 * h
    mT = -thrust
    mT2 = mT * 2.0

    # Stage 1 (derivative at s0).
    k1ax = (mT2 * (b0 * d0 + a0 * c0) + fx) * inv_m
    k1ay = (mT2 * (c0 * d0 - a0 * b0) + fy) * inv_m
    k1az = (mT * (1.0 - 2.0 * (b0 * b0 + c0 * c0)) + fz) * inv_m + g
    k1a = 0.5 * (-b0 * p0 - c0 * q0 - d0 * r0)
    k1b = 0.5 * (a0 * p0 + c0 * r0 - d0 * q0)
    k1c = 0.5 * (a0 * q0 - b0 * r0 + d0 * p0)
    k1d = 0.5 * (a0 * r0 + b0 * q0 - c0 * p0)
    k1p = (tx - jzy * q0 * r0) / jx
    k1q = (ty - jxz * p0 * r0) / jy
    k1r = (tz - jyx * p0 * q0) / jz
    # Stage 2 state and derivative.
    u1 = u0 + hh * k1ax
    v1 = v0 + hh * k1ay
    w1 = w0 + hh * k1az
    a1 = a0 + hh * k1a
    b1 = b0 + hh * k1b
    c1 = c0 + hh * k1c
    d1 = d0 + hh * k1d
    p1 = p0 + hh * k1p
    q1 = q0 + hh * k1q
    r1 = r0 + hh * k1r
    k2ax = (mT2 * (b1 * d1 + a1 * c1) + fx) * inv_m
    k2ay = (mT2 * (c1 * d1 - a1 * b1) + fy) * inv_m
    k2az = (mT * (1.0 - 2.0 * (b1 * b1 + c1 * c1)) + fz) * inv_m + g
    k2a = 0.5 * (-b1 * p1 - c1 * q1 - d1 * r1)
    k2b = 0.5 * (a1 * p1 + c1 * r1 - d1 * q1)
    k2c = 0.5 * (a1 * q1 - b1 * r1 + d1 * p1)
    k2d = 0.5 * (a1 * r1 + b1 * q1 - c1 * p1)
    k2p = (tx - jzy * q1 * r1) / jx
    k2q = (ty - jxz * p1 * r1) / jy
    k2r = (tz - jyx * p1 * q1) / jz
    # Stage 3.
    u2 = u0 + hh * k2ax
    v2 = v0 + hh * k2ay
    w2 = w0 + hh * k2az
    a2 = a0 + hh * k2a
    b2 = b0 + hh * k2b
    c2 = c0 + hh * k2c
    d2 = d0 + hh * k2d
    p2 = p0 + hh * k2p
    q2 = q0 + hh * k2q
    r2 = r0 + hh * k2r
    k3ax = (mT2 * (b2 * d2 + a2 * c2) + fx) * inv_m
    k3ay = (mT2 * (c2 * d2 - a2 * b2) + fy) * inv_m
    k3az = (mT * (1.0 - 2.0 * (b2 * b2 + c2 * c2)) + fz) * inv_m + g
    k3a = 0.5 * (-b2 * p2 - c2 * q2 - d2 * r2)
    k3b = 0.5 * (a2 * p2 + c2 * r2 - d2 * q2)
    k3c = 0.5 * (a2 * q2 - b2 * r2 + d2 * p2)
    k3d = 0.5 * (a2 * r2 + b2 * q2 - c2 * p2)
    k3p = (tx - jzy * q2 * r2) / jx
    k3q = (ty - jxz * p2 * r2) / jy
    k3r = (tz - jyx * p2 * q2) / jz
    # Stage 4.
    u3 = u0 + h * k3ax
    v3 = v0 + h * k3ay
    w3 = w0 + h * k3az
    a3 = a0 + h * k3a
    b3 = b0 + h * k3b
    c3 = c0 + h * k3c
    d3 = d0 + h * k3d
    p3 = p0 + h * k3p
    q3 = q0 + h * k3q
    r3 = r0 + h * k3r
    k4ax = (mT2 * (b3 * d3 + a3 * c3) + fx) * inv_m
    k4ay = (mT2 * (c3 * d3 - a3 * b3) + fy) * inv_m
    k4az = (mT * (1.0 - 2.0 * (b3 * b3 + c3 * c3)) + fz) * inv_m + g
    k4a = 0.5 * (-b3 * p3 - c3 * q3 - d3 * r3)
    k4b = 0.5 * (a3 * p3 + c3 * r3 - d3 * q3)
    k4c = 0.5 * (a3 * q3 - b3 * r3 + d3 * p3)
    k4d = 0.5 * (a3 * r3 + b3 * q3 - c3 * p3)
    k4p = (tx - jzy * q3 * r3) / jx
    k4q = (ty - jxz * p3 * r3) / jy
    k4r = (tz - jyx * p3 * q3) / jz
    h6 = h / 6.0
    # Position derivative at each stage is that stage's velocity.
    qa = a0 + h6 * (k1a + 2.0 * k2a + 2.0 * k3a + k4a)
    qb = b0 + h6 * (k1b + 2.0 * k2b + 2.0 * k3b + k4b)
    qc = c0 + h6 * (k1c + 2.0 * k2c + 2.0 * k3c + k4c)
    qd = d0 + h6 * (k1d + 2.0 * k2d + 2.0 * k3d + k4d)
    n = 1.0 / sqrt(qa * qa + qb * qb + qc * qc + qd * qd)
    return (
        (
            x0 + h6 * (u0 + 2.0 * u1 + 2.0 * u2 + u3),
            y0 + h6 * (v0 + 2.0 * v1 + 2.0 * v2 + v3),
            z0 + h6 * (w0 + 2.0 * w1 + 2.0 * w2 + w3),
        ),
        (
            u0 + h6 * (k1ax + 2.0 * k2ax + 2.0 * k3ax + k4ax),
            v0 + h6 * (k1ay + 2.0 * k2ay + 2.0 * k3ay + k4ay),
            w0 + h6 * (k1az + 2.0 * k2az + 2.0 * k3az + k4az),
        ),
        (qa * n, qb * n, qc * n, qd * n),
        (
            p0 + h6 * (k1p + 2.0 * k2p + 2.0 * k3p + k4p),
            q0 + h6 * (k1q + 2.0 * k2q + 2.0 * k3q + k4q),
            r0 + h6 * (k1r + 2.0 * k2r + 2.0 * k3r + k4r),
        ),
    )
