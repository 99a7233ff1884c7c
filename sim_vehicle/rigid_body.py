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
from dataclasses import dataclass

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


class RigidBody:
    """A 6-DOF rigid body under thrust, torque, gravity and an external force.

    Args:
        mass_kg: mass [kg].
        inertia_kgm2: principal inertia (Jx, Jy, Jz) about FRD axes [kg m^2].
        gravity_mps2: gravity along NED +z [m/s^2].
        state: initial state; default at rest, level, at the NED origin.
    """

    __slots__ = ("_g", "_jx", "_jy", "_jz", "_m", "state")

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
        """Advance the state by ``dt_s`` with inputs held constant; returns the new state."""
        st = self.state
        s0 = (*st.position_ned_m, *st.velocity_ned_mps, *st.quat_frd_to_ned, *st.rates_frd_radps)
        tx, ty, tz = torque_frd_nm
        fx, fy, fz = force_ned_n
        f = self._derivative
        h = dt_s
        k1 = f(s0, thrust_n, tx, ty, tz, fx, fy, fz)
        k2 = f(tuple(a + 0.5 * h * b for a, b in zip(s0, k1)), thrust_n, tx, ty, tz, fx, fy, fz)
        k3 = f(tuple(a + 0.5 * h * b for a, b in zip(s0, k2)), thrust_n, tx, ty, tz, fx, fy, fz)
        k4 = f(tuple(a + h * b for a, b in zip(s0, k3)), thrust_n, tx, ty, tz, fx, fy, fz)
        h6 = h / 6.0
        s1 = [a + h6 * (b + 2.0 * c + 2.0 * d + e) for a, b, c, d, e in zip(s0, k1, k2, k3, k4)]
        qw, qx, qy, qz = s1[6:10]
        n = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        self.state = RigidBodyState(
            (s1[0], s1[1], s1[2]),
            (s1[3], s1[4], s1[5]),
            (qw * n, qx * n, qy * n, qz * n),
            (s1[10], s1[11], s1[12]),
        )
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
