"""Quad-X rotor set: allocation with prioritised saturation, first-order motor lag, produced wrench.

Geometry and numbering follow PX4's ``quad_x`` airframe (FRD body, rotors at 45 deg, moment
arm a = arm_length / sqrt(2) along x and y)::

    rotor  position (x, y)   spin (seen from above)   roll  pitch  yaw   signs of dF_i
      1    front right (+a, +a)  CCW                     -1    +1    +1
      2    rear left   (-a, -a)  CCW                     +1    -1    +1
      3    front left  (+a, -a)  CW                      +1    +1    -1
      4    rear right  (-a, +a)  CW                      -1    -1    -1

Rotor i at speed w_i [rad/s] produces thrust F_i = k_f w_i^2 [N] along body -z and a yaw
reaction moment k_m w_i^2 [N m] opposite to its spin: a CCW rotor (seen from above) pushes
the body clockwise seen from above, which is +z (yaw right) in FRD. The wrench is::

    T     = F1 + F2 + F3 + F4
    tau_x = a (-F1 + F2 + F3 - F4)          (r x F with F = (0, 0, -F_i))
    tau_y = a ( F1 - F2 + F3 - F4)
    tau_z = kappa (F1 + F2 - F3 - F4)       kappa = k_m / k_f [m]

and its exact inverse F_i = T/4 + s_xi tau_x / (4a) + s_yi tau_y / (4a) + s_zi tau_z / (4 kappa).

Saturation (per-rotor thrust limits F_min = k_f w_min^2, F_max = k_f w_max^2), in priority
order: (1) the collective thrust is clamped to [4 F_min, 4 F_max] and then kept exactly;
(2) the roll/pitch torque pair is scaled by the largest factor in [0, 1] that keeps every
rotor within limits (its direction is kept); (3) the yaw torque is scaled likewise with the
remaining margin. Unsaturated commands are reproduced exactly.

Motor lag: each rotor speed follows its command through a first-order lag
dw/dt = (w_cmd - w) / tau_m, integrated exactly over a step (w += (1 - e^(-dt/tau_m))
(w_cmd - w)); tau_m = 0 means the speed equals the command.
"""

from __future__ import annotations

import math

from sim_vehicle.config import VehicleConfig

Vec3 = tuple[float, float, float]
Rotor4 = tuple[float, float, float, float]

#: Rotor positions (x, y) in FRD in units of the moment arm a, PX4 quad_x order.
ROTOR_POSITIONS_A: tuple[tuple[float, float], ...] = ((1.0, 1.0), (-1.0, -1.0), (1.0, -1.0), (-1.0, 1.0))
#: Spin direction seen from above: +1 CCW (yaw moment +z FRD), -1 CW.
ROTOR_SPIN: Rotor4 = (1.0, 1.0, -1.0, -1.0)

#: Saturation flags reported by :meth:`QuadXRotors.allocate` (bit set).
SAT_THRUST = 1
SAT_ROLL_PITCH = 2
SAT_YAW = 4

_isfinite = math.isfinite


class QuadXRotors:
    """Four rotors in PX4 Quad-X order with allocation, speed limits and motor lag.

    Args:
        config: the vehicle configuration (geometry, coefficients, limits, lag).
    """

    __slots__ = (
        "_alpha",
        "_alpha_dt",
        "_cache_cmd",
        "_cache_wrench",
        "_fmax",
        "_fmin",
        "_inv_4a",
        "_inv_4k",
        "_inv_kf",
        "_kf",
        "_tau",
        "a_m",
        "kappa_m",
        "last_saturation",
        "rotor_speed_cmd_radps",
        "rotor_speeds_radps",
        "rotor_thrust_cmd_n",
        "wmax",
        "wmin",
    )

    def __init__(self, config: VehicleConfig) -> None:
        self._kf = config.rotor_thrust_coeff_nps2
        self._inv_kf = 1.0 / self._kf
        self.kappa_m = config.yaw_moment_ratio_m
        self.a_m = config.arm_length_m / math.sqrt(2.0)
        self._inv_4a = 0.25 / self.a_m
        self._inv_4k = 0.25 / self.kappa_m
        self.wmin = config.rotor_speed_min_radps
        self.wmax = config.rotor_speed_max_radps
        self._fmin = config.rotor_thrust_min_n
        self._fmax = config.rotor_thrust_max_n
        self._tau = config.motor_time_constant_s
        self._alpha_dt = -1.0
        self._alpha = 1.0
        self.reset()

    def reset(self, speeds_radps: Rotor4 | None = None) -> None:
        """Set the rotor speeds (default: all at the minimum speed) and clear the flags."""
        w = self.wmin
        self.rotor_speeds_radps: Rotor4 = speeds_radps if speeds_radps is not None else (w, w, w, w)
        self.rotor_speed_cmd_radps: Rotor4 = self.rotor_speeds_radps
        self.rotor_thrust_cmd_n: Rotor4 = tuple(self._kf * s * s for s in self.rotor_speeds_radps)  # type: ignore[assignment]
        self.last_saturation = 0
        self._cache_cmd: tuple[float, float, float, float] | None = None
        self._cache_wrench = (0.0, 0.0, 0.0, 0.0)

    # --- pure maps -----------------------------------------------------------------

    def wrench(self, rotor_thrusts_n: Rotor4) -> tuple[float, float, float, float]:
        """(thrust [N], tau_x, tau_y, tau_z [N m] FRD) of four rotor thrusts [N]."""
        f1, f2, f3, f4 = rotor_thrusts_n
        a = self.a_m
        return (
            f1 + f2 + f3 + f4,
            a * (-f1 + f2 + f3 - f4),
            a * (f1 - f2 + f3 - f4),
            self.kappa_m * (f1 + f2 - f3 - f4),
        )

    def allocate(self, thrust_n: float, tx: float, ty: float, tz: float) -> Rotor4:
        """Rotor thrusts [N] for a (thrust [N], FRD torque [N m]) command, saturated by priority.

        Sets :attr:`last_saturation` (SAT_THRUST | SAT_ROLL_PITCH | SAT_YAW bits). A
        non-finite command is treated as zero thrust and torque.
        """
        fmin = self._fmin
        fmax = self._fmax
        sat = 0
        if not (_isfinite(thrust_n) and _isfinite(tx) and _isfinite(ty) and _isfinite(tz)):
            thrust_n = tx = ty = tz = 0.0  # never let a NaN reach the rotors
        t = 0.25 * thrust_n
        if t > fmax:
            t = fmax
            sat = SAT_THRUST
        elif t < fmin:
            t = fmin
            sat = SAT_THRUST
        x = tx * self._inv_4a
        y = ty * self._inv_4a
        z = tz * self._inv_4k
        # Roll/pitch parts: r1 = -x + y, r2 = -r1, r3 = x + y, r4 = -r3 -> max |r_i| = |x| + |y|.
        m_rp = abs(x) + abs(y)
        room = min(fmax - t, t - fmin)
        if m_rp > room:
            k = room / m_rp if m_rp > 0.0 else 0.0
            x *= k
            y *= k
            sat |= SAT_ROLL_PITCH
        b1 = t - x + y
        b2 = t + x - y
        b3 = t + x + y
        b4 = t - x - y
        if z != 0.0:
            az = abs(z)
            if z > 0.0:  # rotors 1, 2 up by z, rotors 3, 4 down by z
                room_z = min(fmax - b1, fmax - b2, b3 - fmin, b4 - fmin)
            else:
                room_z = min(b1 - fmin, b2 - fmin, fmax - b3, fmax - b4)
            if az > room_z:
                room_z = max(room_z, 0.0)
                z = room_z if z > 0.0 else -room_z
                sat |= SAT_YAW
        f1 = b1 + z
        f2 = b2 + z
        f3 = b3 - z
        f4 = b4 - z
        # Round-off guard: never leave the physical range.
        f1 = fmin if f1 < fmin else (fmax if f1 > fmax else f1)
        f2 = fmin if f2 < fmin else (fmax if f2 > fmax else f2)
        f3 = fmin if f3 < fmin else (fmax if f3 > fmax else f3)
        f4 = fmin if f4 < fmin else (fmax if f4 > fmax else f4)
        self.last_saturation = sat
        return (f1, f2, f3, f4)

    # --- dynamics --------------------------------------------------------------------

    def step(self, dt_s: float, thrust_n: float, tx: float, ty: float,
             tz: float) -> tuple[float, float, float, float]:
        """Allocate, command the rotor speeds, advance the motor lag by ``dt_s`` [s].

        Returns the produced (thrust [N], tau_x, tau_y, tau_z [N m] FRD) at the end of the
        step (held over the next physics step by the plant).
        """
        cmd = (thrust_n, tx, ty, tz)
        if cmd == self._cache_cmd:
            # Same command as the last step (substeps of one control period): same allocation.
            if self._tau <= 0.0:
                return self._cache_wrench
            c1, c2, c3, c4 = self.rotor_speed_cmd_radps
        else:
            f = self.allocate(thrust_n, tx, ty, tz)
            self.rotor_thrust_cmd_n = f
            ik = self._inv_kf
            c1 = math.sqrt(f[0] * ik)
            c2 = math.sqrt(f[1] * ik)
            c3 = math.sqrt(f[2] * ik)
            c4 = math.sqrt(f[3] * ik)
            self.rotor_speed_cmd_radps = (c1, c2, c3, c4)
            self._cache_cmd = cmd
        if self._tau > 0.0:
            if dt_s != self._alpha_dt:
                self._alpha_dt = dt_s
                self._alpha = 1.0 - math.exp(-dt_s / self._tau) if dt_s > 0.0 else 0.0
            al = self._alpha
            w1, w2, w3, w4 = self.rotor_speeds_radps
            w1 += al * (c1 - w1)
            w2 += al * (c2 - w2)
            w3 += al * (c3 - w3)
            w4 += al * (c4 - w4)
            self.rotor_speeds_radps = (w1, w2, w3, w4)
            kf = self._kf
            f1 = kf * w1 * w1
            f2 = kf * w2 * w2
            f3 = kf * w3 * w3
            f4 = kf * w4 * w4
            a = self.a_m
            return (f1 + f2 + f3 + f4, a * (-f1 + f2 + f3 - f4), a * (f1 - f2 + f3 - f4),
                    self.kappa_m * (f1 + f2 - f3 - f4))
        self.rotor_speeds_radps = (c1, c2, c3, c4)
        # Without lag the produced thrusts are the allocated ones (no sqrt/square round trip).
        self._cache_wrench = w = self.wrench(self.rotor_thrust_cmd_n)
        return w

    def produced(self) -> tuple[float, float, float, float]:
        """(thrust [N], tau_x, tau_y, tau_z [N m] FRD) at the current rotor speeds."""
        kf = self._kf
        w1, w2, w3, w4 = self.rotor_speeds_radps
        return self.wrench((kf * w1 * w1, kf * w2 * w2, kf * w3 * w3, kf * w4 * w4))
