"""PX4-style flight-control cascade (NED world, FRD body, SI units): the bundled vehicle's
autonomous loops (hold, take-off, land) and the cascade baseline's.

position --P--> velocity setpoint --PID--> acceleration setpoint --> thrust vector
  --> (attitude quaternion setpoint with yaw, collective thrust [N])
attitude --quaternion-error P (PX4 reduced-attitude / yaw-weight prioritisation)--> body-rate setpoint
body rates --PID (derivative on measurement, feed-forward, anti-windup)--> torque FRD [N m]

It mirrors PX4's ``PositionControl``, ``AttitudeControl`` and ``RateControl`` (v1.14) with
physical units: the rate controller's gains are angular accelerations per unit error and are
multiplied by the inertia, so a proportional gain *is* the rate loop's bandwidth on a rigid
body; the position controller works in m/s^2 and N (it knows mass and gravity, PX4 uses the
hover-thrust estimate).

Gain design (bandwidth targets, each loop about 3-4x slower than the one inside it):

* rate loop: bandwidth 20 rad/s roll/pitch, 8 rad/s yaw (P = bandwidth), PI zero at a tenth
  of it (I = P^2 / 10); with a 25 ms motor lag the roll loop has damping 1/(2 sqrt(P tau))
  = 0.71. No D and no feed-forward by default (PX4: MC_*RATE_D small, *_FF = 0).
* attitude: 5 rad/s roll/pitch (rate / 4), 2.8 rad/s yaw (yaw rate / 3), PX4 yaw weight 0.4;
  as in PX4 the yaw P is the effective gain (divided by the yaw weight inside).
* velocity: 1.8 1/s horizontal (attitude / 3), 4 1/s vertical (thrust acts directly);
  integral 0.4 / 2.0 1/s^2, horizontal D 0.2 (PX4 MPC_*_VEL_*_ACC defaults).
* position: 0.95 1/s horizontal, 1.0 1/s vertical (velocity / 2; PX4 MPC_XY_P, MPC_Z_P).

Resulting closed loops (P parts, linearised about hover; the tests check the first and last):
roll/pitch attitude s^2 + 20 s + 100 (double pole at -10 rad/s, critically damped); yaw
s^2 + 8 s + 22.4 (4.7 rad/s, damping 0.85); horizontal position s^2 + 1.8 s + 1.71
(1.3 rad/s, damping 0.69); vertical position s^2 + 4 s + 4 (double pole at -2 rad/s).

For the SET_ATTITUDE_TARGET path, :meth:`RateGains.one_period` gives the gains for which
one control period realises the torque a client inverted from ``w_sp = w + dt J^-1 (tau - w x
J w)``: P = 1/dt with gyroscopic compensation (deadbeat on a rigid body).

Every controller guards its inputs: a non-finite input gives a zero (or hover) output and is
counted in ``nonfinite_inputs``; no output is ever NaN or unbounded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

from ucfas_mav.core.frames import quat_multiply


class VehicleConfig(Protocol):
    """What the cascade needs of a vehicle (``sim_vehicle.config.VehicleConfig`` has it)."""

    @property
    def mass_kg(self) -> float: ...  # [kg]
    @property
    def gravity_mps2(self) -> float: ...  # [m/s^2]
    @property
    def inertia_kgm2(self) -> tuple[float, float, float]: ...  # diagonal, FRD [kg m^2]
    @property
    def max_thrust_n(self) -> float: ...  # collective thrust limit [N]
    @property
    def max_torque_nm(self) -> tuple[float, float, float]: ...  # FRD torque limits [N m]

#: Hamilton product a * b (``ucfas_mav.core.frames.quat_multiply``).
quat_mul = quat_multiply

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

_ZERO: Vec3 = (0.0, 0.0, 0.0)
_ID_QUAT: Quat = (1.0, 0.0, 0.0, 0.0)
_isfinite = math.isfinite


def _finite(*values: float) -> bool:
    return all(_isfinite(v) for v in values)


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


# --- quaternion helpers (w, x, y, z), Hamilton, body -> world ----------------------------


def quat_conj(q: Quat) -> Quat:
    """Conjugate (the inverse of a unit quaternion)."""
    return (q[0], -q[1], -q[2], -q[3])


def quat_normalize(q: Quat) -> Quat:
    """q / |q| (identity for a zero quaternion)."""
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    if not n > 1e-12 or not _isfinite(n):
        return _ID_QUAT
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def quat_dcm_z(q: Quat) -> Vec3:
    """Third column of R(q): the body z axis expressed in the world frame."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y))


def quat_from_two_vectors(v1: Vec3, v2: Vec3) -> Quat:
    """Shortest rotation taking direction v1 to direction v2 (PX4 ``Quatf(v1, v2)``)."""
    cx = v1[1] * v2[2] - v1[2] * v2[1]
    cy = v1[2] * v2[0] - v1[0] * v2[2]
    cz = v1[0] * v2[1] - v1[1] * v2[0]
    dot = v1[0] * v2[0] + v1[1] * v2[1] + v1[2] * v2[2]
    n1 = v1[0] * v1[0] + v1[1] * v1[1] + v1[2] * v1[2]
    n2 = v2[0] * v2[0] + v2[1] * v2[1] + v2[2] * v2[2]
    if cx * cx + cy * cy + cz * cz < 1e-12 * n1 * n2 and dot < 0.0:
        # Opposite vectors: rotate pi about any axis orthogonal to v1.
        ax, ay, az = abs(v1[0]), abs(v1[1]), abs(v1[2])
        if ax < ay and ax < az:
            o = (0.0, v1[2], -v1[1])
        elif ay < az:
            o = (-v1[2], 0.0, v1[0])
        else:
            o = (v1[1], -v1[0], 0.0)
        return quat_normalize((0.0, *o))
    return quat_normalize((dot + math.sqrt(n1 * n2), cx, cy, cz))


def quat_from_dcm_columns(bx: Vec3, by: Vec3, bz: Vec3) -> Quat:
    """Quaternion of the rotation matrix with columns bx, by, bz (Shepperd's method)."""
    r00, r10, r20 = bx
    r01, r11, r21 = by
    r02, r12, r22 = bz
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 > r11 and r00 > r22:
        s = math.sqrt(1.0 + r00 - r11 - r22) * 2.0
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 > r22:
        s = math.sqrt(1.0 + r11 - r00 - r22) * 2.0
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = math.sqrt(1.0 + r22 - r00 - r11) * 2.0
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    if q[0] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    return quat_normalize(q)


def body_z_to_attitude(body_z_ned: Vec3, yaw_rad: float) -> Quat:
    """Attitude whose FRD z axis is ``body_z_ned`` (unit, NED) with heading ``yaw_rad`` (PX4)."""
    zx, zy, zz = body_z_ned
    ycx, ycy = -math.sin(yaw_rad), math.cos(yaw_rad)
    # body_x = y_C x body_z, with y_C = (-sin yaw, cos yaw, 0)
    bx = (ycy * zz, -ycx * zz, ycx * zy - ycy * zx)
    if zz < 0.0:
        bx = (-bx[0], -bx[1], -bx[2])
    n = math.sqrt(bx[0] * bx[0] + bx[1] * bx[1] + bx[2] * bx[2])
    bx = (0.0, 0.0, 1.0) if n < 1e-06 else (bx[0] / n, bx[1] / n, bx[2] / n)
    by = (zy * bx[2] - zz * bx[1], zz * bx[0] - zx * bx[2], zx * bx[1] - zy * bx[0])
    return quat_from_dcm_columns(bx, by, (zx, zy, zz))


class StateLike(Protocol):
    """What the cascade reads: a :class:`sim_vehicle.plant.PlantState` or anything alike."""

    position_ned_m: Vec3
    velocity_ned_mps: Vec3
    quat_frd_to_ned: Quat
    rates_frd_radps: Vec3


# --- rate control ------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class RateGains:
    """Body-rate PID gains, per FRD axis, as angular acceleration per unit error.

    torque = J (p e + i integral(e) - d d(w)/dt + ff w_sp + accel_ff) [+ w x J w], e = w_sp - w.

    Attributes:
        p: proportional [1/s] (= loop bandwidth on a rigid body).
        i: integral [1/s^2].
        d: derivative on the measured rate (not the error: no kick on setpoint steps) [-].
        ff: rate feed-forward [1/s].
        integrator_limit_radps2: bound on the integral's contribution [rad/s^2].
        d_cutoff_hz: first-order low-pass on the derivative [Hz]; 0 = unfiltered.
        gyroscopic_compensation: add w x J w (exact inversion of Euler's equation).
    """

    p: Vec3 = (20.0, 20.0, 8.0)
    i: Vec3 = (40.0, 40.0, 6.4)
    d: Vec3 = (0.0, 0.0, 0.0)
    ff: Vec3 = (0.0, 0.0, 0.0)
    integrator_limit_radps2: Vec3 = (60.0, 60.0, 20.0)
    d_cutoff_hz: float = 0.0
    gyroscopic_compensation: bool = False

    @classmethod
    def from_bandwidth(cls, roll_pitch_radps: float = 20.0, yaw_radps: float = 8.0,
                       integral_ratio: float = 0.1) -> RateGains:
        """P = bandwidth, I = integral_ratio * P^2 (PI zero at integral_ratio * bandwidth)."""
        if not (roll_pitch_radps > 0 and yaw_radps > 0 and integral_ratio >= 0):
            raise ValueError("rate bandwidths must be > 0 and integral_ratio >= 0")
        rp, y = roll_pitch_radps, yaw_radps
        return cls(
            p=(rp, rp, y),
            i=(integral_ratio * rp * rp, integral_ratio * rp * rp, integral_ratio * y * y),
            integrator_limit_radps2=(3.0 * rp, 3.0 * rp, 2.5 * y),
        )

    @classmethod
    def one_period(cls, control_period_s: float) -> RateGains:
        """Deadbeat gains: one control period reaches the rate setpoint (P = 1/dt, no I)."""
        if not (control_period_s > 0 and _isfinite(control_period_s)):
            raise ValueError(f"control_period_s must be > 0, got {control_period_s!r}")
        k = 1.0 / control_period_s
        return cls(p=(k, k, k), i=_ZERO, integrator_limit_radps2=_ZERO, gyroscopic_compensation=True)


class RateController:
    """Body-rate PID to torque FRD [N m] (PX4 ``RateControl`` in physical units).

    Args:
        inertia_kgm2: (Jx, Jy, Jz) [kg m^2].
        torque_limit_nm: per-axis output bound [N m] (the vehicle's max torque).
        gains: :class:`RateGains` (may be replaced later through :attr:`gains`).
    """

    def __init__(self, inertia_kgm2: Vec3, torque_limit_nm: Vec3, gains: RateGains | None = None) -> None:
        self.inertia_kgm2 = tuple(float(j) for j in inertia_kgm2)
        self.torque_limit_nm = tuple(float(t) for t in torque_limit_nm)
        if not all(_isfinite(v) and v > 0 for v in (*self.inertia_kgm2, *self.torque_limit_nm)):
            raise ValueError("inertia and torque limits must be positive and finite")
        self.gains = gains if gains is not None else RateGains()
        self.nonfinite_inputs = 0
        self.reset()

    @property
    def gains(self) -> RateGains:
        """The gains in use."""
        return self._gains

    @gains.setter
    def gains(self, gains: RateGains) -> None:
        self._gains = gains
        self._k = (*gains.p, *gains.i, *gains.d, *gains.ff, *gains.integrator_limit_radps2)
        self._alpha_dt = -1.0
        self._alpha = 1.0

    @classmethod
    def for_vehicle(cls, config: VehicleConfig, gains: RateGains | None = None) -> RateController:
        """A rate controller with the vehicle's inertia and max torque."""
        return cls(config.inertia_kgm2, config.max_torque_nm, gains)

    def reset(self) -> None:
        """Clear the integrator and the derivative memory."""
        self.integral_radps2: list[float] = [0.0, 0.0, 0.0]
        self._prev_rates: Vec3 | None = None
        self._dterm: list[float] = [0.0, 0.0, 0.0]
        #: Per-axis flags: the last output hit the torque limit.
        self.saturated: tuple[bool, bool, bool] = (False, False, False)

    def compute(self, rates_sp_frd_radps: Vec3, rates_frd_radps: Vec3, dt_s: float,
                accel_ff_frd_radps2: Vec3 = _ZERO) -> Vec3:
        """Torque FRD [N m] for a rate setpoint [rad/s], measured rates [rad/s], step [s]."""
        sx, sy, sz = rates_sp_frd_radps
        p, q, r = rates_frd_radps
        fx, fy, fz = accel_ff_frd_radps2
        chk = sx + sy + sz + p + q + r + fx + fy + fz + dt_s
        if (chk - chk != 0.0 or not dt_s > 0.0) and not (
            _finite(sx, sy, sz, p, q, r, fx, fy, fz, dt_s) and dt_s > 0.0
        ):
            self.nonfinite_inputs += 1
            return _ZERO
        g = self._gains
        kpx, kpy, kpz, kix, kiy, kiz, kdx, kdy, kdz, kfx, kfy, kfz, ilx, ily, ilz = self._k
        prev = self._prev_rates
        self._prev_rates = rates_frd_radps
        ii = self.integral_radps2
        ex = sx - p
        ey = sy - q
        ez = sz - r
        ax = kpx * ex + ii[0] + kfx * sx + fx
        ay = kpy * ey + ii[1] + kfy * sy + fy
        az = kpz * ez + ii[2] + kfz * sz + fz
        if kdx != 0.0 or kdy != 0.0 or kdz != 0.0:
            if dt_s != self._alpha_dt:
                self._alpha_dt = dt_s
                fc = g.d_cutoff_hz
                self._alpha = 1.0 - math.exp(-2.0 * math.pi * fc * dt_s) if fc > 0.0 else 1.0
            al = self._alpha
            dd = self._dterm
            if prev is not None:
                dd[0] += al * ((p - prev[0]) / dt_s - dd[0])
                dd[1] += al * ((q - prev[1]) / dt_s - dd[1])
                dd[2] += al * ((r - prev[2]) / dt_s - dd[2])
            ax -= kdx * dd[0]
            ay -= kdy * dd[1]
            az -= kdz * dd[2]
        jx, jy, jz = self.inertia_kgm2
        tx = jx * ax
        ty = jy * ay
        tz = jz * az
        if g.gyroscopic_compensation:
            tx += (jz - jy) * q * r
            ty += (jx - jz) * p * r
            tz += (jy - jx) * p * q
        lx, ly, lz = self.torque_limit_nm
        satx = tx > lx or tx < -lx
        saty = ty > ly or ty < -ly
        satz = tz > lz or tz < -lz
        # Anti-windup: integrate unless saturated with the error pushing further out.
        if kix > 0.0 and not (satx and ex * tx > 0.0):
            v = ii[0] + kix * ex * dt_s
            ii[0] = ilx if v > ilx else (-ilx if v < -ilx else v)
        if kiy > 0.0 and not (saty and ey * ty > 0.0):
            v = ii[1] + kiy * ey * dt_s
            ii[1] = ily if v > ily else (-ily if v < -ily else v)
        if kiz > 0.0 and not (satz and ez * tz > 0.0):
            v = ii[2] + kiz * ez * dt_s
            ii[2] = ilz if v > ilz else (-ilz if v < -ilz else v)
        self.saturated = (satx, saty, satz)
        return (
            lx if tx > lx else (-lx if tx < -lx else tx),
            ly if ty > ly else (-ly if ty < -ly else ty),
            lz if tz > lz else (-lz if tz < -lz else tz),
        )

    def compute_normalized(self, rates_sp_frd_radps: Vec3, rates_frd_radps: Vec3, dt_s: float) -> Vec3:
        """As :meth:`compute`, divided by the torque limits: each axis in [-1, 1]."""
        t = self.compute(rates_sp_frd_radps, rates_frd_radps, dt_s)
        lx, ly, lz = self.torque_limit_nm
        return (t[0] / lx, t[1] / ly, t[2] / lz)


# --- attitude control ------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class AttitudeGains:
    """Quaternion-error P gains (PX4 MC_ROLL_P, MC_PITCH_P, MC_YAW_P) and limits.

    Attributes:
        p: rate setpoint per attitude error, FRD [1/s]. As in PX4, ``p[2]`` is the effective
            yaw gain: a pure (small) yaw error e gives a yaw-rate setpoint p[2] * e whatever
            the yaw weight (the controller divides it by the weight, see below).
        yaw_weight: PX4 MC_YAW_WEIGHT in [0, 1]: yaw error is corrected only after the
            thrust axis (reduced attitude) is aligned, at this fraction; the yaw P gain is
            divided by it (PX4 ``AttitudeControl::setProportionalGain``: "compensate for the
            effect of the yaw weight rescaling the output", skipped for a weight <= 1e-4,
            where yaw is not controlled at all).
        rate_limit_radps: bound on the rate setpoint, FRD [rad/s].
    """

    p: Vec3 = (5.0, 5.0, 2.8)
    yaw_weight: float = 0.4
    rate_limit_radps: Vec3 = (math.radians(220.0), math.radians(220.0), math.radians(200.0))


class AttitudeController:
    """Attitude quaternion setpoint to body-rate setpoint (PX4 ``AttitudeControl``)."""

    def __init__(self, gains: AttitudeGains | None = None) -> None:
        self.gains = gains if gains is not None else AttitudeGains()
        self.nonfinite_inputs = 0

    @property
    def gains(self) -> AttitudeGains:
        """The gains in use (may be replaced; the yaw-weight compensation follows)."""
        return self._gains

    @gains.setter
    def gains(self, gains: AttitudeGains) -> None:
        yw = gains.yaw_weight
        if not 0.0 <= yw <= 1.0:
            raise ValueError(f"yaw_weight must be in [0, 1], got {yw}")
        self._gains = gains
        # PX4 setProportionalGain: the yaw error is scaled by the weight below, so the yaw P
        # is divided by it and the small-error yaw response is p[2] (rad/s per rad).
        px, py, pz = gains.p
        self._p = (px, py, pz / yw if yw > 1e-4 else pz)

    def compute(self, quat_sp_frd_to_ned: Quat, quat_frd_to_ned: Quat,
                yaw_rate_ff_radps: float = 0.0) -> Vec3:
        """Body-rate setpoint FRD [rad/s] from desired and measured attitude (and a yaw-rate ff)."""
        chk = sum(quat_sp_frd_to_ned) + sum(quat_frd_to_ned) + yaw_rate_ff_radps
        if chk - chk != 0.0 and not _finite(*quat_sp_frd_to_ned, *quat_frd_to_ned, yaw_rate_ff_radps):
            self.nonfinite_inputs += 1
            return _ZERO
        g = self.gains
        q = quat_normalize(quat_frd_to_ned)
        qd = quat_normalize(quat_sp_frd_to_ned)
        e_z = quat_dcm_z(q)
        e_z_d = quat_dcm_z(qd)
        qd_red = quat_from_two_vectors(e_z, e_z_d)
        # Thrust axis to be flipped: the reduced attitude is ill defined, use the full one.
        flip = abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5
        qd_red = qd if flip else quat_mul(qd_red, q)
        q_mix = quat_mul(quat_conj(qd_red), qd)
        if q_mix[0] < 0.0:
            q_mix = (-q_mix[0], -q_mix[1], -q_mix[2], -q_mix[3])
        mw = _clamp(q_mix[0], -1.0, 1.0)
        mz = _clamp(q_mix[3], -1.0, 1.0)
        yw = g.yaw_weight
        qd = quat_mul(qd_red, (math.cos(yw * math.acos(mw)), 0.0, 0.0, math.sin(yw * math.asin(mz))))
        qe = quat_mul(quat_conj(q), qd)
        sgn = 2.0 if qe[0] >= 0.0 else -2.0
        px, py, pz = self._p
        rx = sgn * qe[1] * px
        ry = sgn * qe[2] * py
        rz = sgn * qe[3] * pz
        # Yaw-rate feed-forward about the world z axis, expressed in the body frame (R^T e_z).
        zb = quat_dcm_z(quat_conj(q))
        rx += zb[0] * yaw_rate_ff_radps
        ry += zb[1] * yaw_rate_ff_radps
        rz += zb[2] * yaw_rate_ff_radps
        lx, ly, lz = g.rate_limit_radps
        return (_clamp(rx, -lx, lx), _clamp(ry, -ly, ly), _clamp(rz, -lz, lz))


# --- position control -------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class PositionGains:
    """Position/velocity gains and limits (PX4 MPC_* names in brackets).

    Attributes:
        pos_p_xy, pos_p_z: position P [1/s] (MPC_XY_P, MPC_Z_P).
        vel_p_xy, vel_p_z: velocity P [1/s] (MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC).
        vel_i_xy, vel_i_z: velocity I [1/s^2] (MPC_*_VEL_I_ACC).
        vel_d_xy, vel_d_z: velocity D [-] (MPC_*_VEL_D_ACC), on the measured acceleration.
        vel_max_xy_mps: horizontal speed limit [m/s] (MPC_XY_VEL_MAX).
        vel_max_up_mps, vel_max_down_mps: vertical speed limits [m/s] (MPC_Z_VEL_MAX_UP/DN).
        acc_max_xy_mps2: horizontal acceleration setpoint limit [m/s^2] (MPC_ACC_HOR_MAX).
        tilt_max_rad: maximum tilt of the thrust axis [rad] (MPC_TILTMAX_AIR).
        thrust_min_frac, thrust_max_frac: collective thrust limits as fractions of the
            vehicle's max thrust (MPC_THR_MIN, MPC_THR_MAX).
        decouple_horizontal_vertical: MPC_ACC_DECOUPLE (PX4 default on): the tilt ignores
            the vertical acceleration demand (body z from (-a_x, -a_y, g)), so a climb does
            not change the tilt; off, body z is along (-a_x, -a_y, g - a_z) and the produced
            acceleration equals the demand exactly (the z specific force floored at 0.1 g so
            the thrust never points down).
    """

    pos_p_xy: float = 0.95
    pos_p_z: float = 1.0
    vel_p_xy: float = 1.8
    vel_p_z: float = 4.0
    vel_i_xy: float = 0.4
    vel_i_z: float = 2.0
    vel_d_xy: float = 0.2
    vel_d_z: float = 0.0
    vel_max_xy_mps: float = 5.0
    vel_max_up_mps: float = 3.0
    vel_max_down_mps: float = 1.5
    acc_max_xy_mps2: float = 5.0
    tilt_max_rad: float = math.radians(45.0)
    thrust_min_frac: float = 0.12
    thrust_max_frac: float = 1.0
    decouple_horizontal_vertical: bool = True


@dataclass(frozen=True, slots=True)
class PositionSetpoint:
    """What the position controller tracks (NED, SI).

    Attributes:
        position_ned_m: position setpoint [m] (used on the axes flagged below).
        velocity_ned_mps: velocity feed-forward [m/s]; on an axis without position control
            it is the velocity setpoint (e.g. climb or land speed).
        acceleration_ned_mps2: acceleration feed-forward [m/s^2].
        yaw_rad: heading setpoint [rad]; yaw_rate_radps: its feed-forward [rad/s].
        control_xy_position, control_z_position: close the position loop on xy / z.
    """

    position_ned_m: Vec3
    velocity_ned_mps: Vec3 = _ZERO
    acceleration_ned_mps2: Vec3 = _ZERO
    yaw_rad: float = 0.0
    yaw_rate_radps: float = 0.0
    control_xy_position: bool = True
    control_z_position: bool = True


@dataclass(frozen=True, slots=True)
class AttitudeSetpoint:
    """Output of the position controller.

    Attributes:
        quat_frd_to_ned: attitude setpoint.
        thrust_n: collective thrust setpoint [N].
        yaw_rate_ff_radps: yaw-rate feed-forward [rad/s].
        velocity_sp_ned_mps, acceleration_sp_ned_mps2: internal setpoints (telemetry).
    """

    quat_frd_to_ned: Quat
    thrust_n: float
    yaw_rate_ff_radps: float = 0.0
    velocity_sp_ned_mps: Vec3 = _ZERO
    acceleration_sp_ned_mps2: Vec3 = _ZERO


class PositionController:
    """Position P, velocity PID, acceleration to thrust vector and attitude (PX4 ``PositionControl``).

    Args:
        mass_kg, gravity_mps2: the vehicle's mass [kg] and gravity [m/s^2].
        max_thrust_n: thrust at throttle 1.0 [N].
        gains: :class:`PositionGains`.
    """

    def __init__(self, mass_kg: float, gravity_mps2: float, max_thrust_n: float,
                 gains: PositionGains | None = None) -> None:
        if not all(_isfinite(v) and v > 0 for v in (mass_kg, gravity_mps2, max_thrust_n)):
            raise ValueError("mass, gravity and max thrust must be positive and finite")
        self.mass_kg = float(mass_kg)
        self.gravity_mps2 = float(gravity_mps2)
        self.max_thrust_n = float(max_thrust_n)
        self.gains = gains if gains is not None else PositionGains()
        self.nonfinite_inputs = 0
        self.reset()

    @classmethod
    def for_vehicle(cls, config: VehicleConfig, gains: PositionGains | None = None) -> PositionController:
        """A position controller with the vehicle's mass, gravity and max thrust."""
        return cls(config.mass_kg, config.gravity_mps2, config.max_thrust_n, gains)

    @property
    def hover_thrust_n(self) -> float:
        """m g [N]."""
        return self.mass_kg * self.gravity_mps2

    def reset(self) -> None:
        """Clear the velocity integrator and derivative memory."""
        self.vel_integral_mps2: list[float] = [0.0, 0.0, 0.0]
        self._prev_vel: Vec3 | None = None
        self._last_thrust_n = self.hover_thrust_n
        self._last_sat = 0  # -1 at minimum thrust, +1 at maximum

    def compute(self, dt_s: float, position_ned_m: Vec3, velocity_ned_mps: Vec3, setpoint: PositionSetpoint,
                acceleration_ned_mps2: Vec3 | None = None,
                yaw_now_rad: float | None = None) -> AttitudeSetpoint:
        """Attitude and thrust setpoint for the current position [m] and velocity [m/s].

        ``acceleration_ned_mps2`` (measured) feeds the velocity D term; without it the
        velocity is differenced. Non-finite inputs give a level hover setpoint.
        """
        sp = setpoint
        chk = (dt_s + sum(position_ned_m) + sum(velocity_ned_mps) + sum(sp.position_ned_m)
               + sum(sp.velocity_ned_mps) + sum(sp.acceleration_ned_mps2) + sp.yaw_rad + sp.yaw_rate_radps
               + (sum(acceleration_ned_mps2) if acceleration_ned_mps2 is not None else 0.0))
        # (A sum that overflows although every term is finite takes the exact check.)
        bad = chk - chk != 0.0 and not _finite(
            dt_s, *position_ned_m, *velocity_ned_mps, *sp.position_ned_m, *sp.velocity_ned_mps,
            *sp.acceleration_ned_mps2, sp.yaw_rad, sp.yaw_rate_radps,
            *(() if acceleration_ned_mps2 is None else acceleration_ned_mps2))
        if bad or not dt_s > 0.0:
            self.nonfinite_inputs += 1
            yaw = yaw_now_rad if yaw_now_rad is not None and _isfinite(yaw_now_rad) else 0.0
            return AttitudeSetpoint(body_z_to_attitude((0.0, 0.0, 1.0), yaw), self.hover_thrust_n)
        g = self.gains
        # Position P -> velocity setpoint.
        vff = sp.velocity_ned_mps
        if sp.control_xy_position:
            vx = g.pos_p_xy * (sp.position_ned_m[0] - position_ned_m[0]) + vff[0]
            vy = g.pos_p_xy * (sp.position_ned_m[1] - position_ned_m[1]) + vff[1]
        else:
            vx, vy = vff[0], vff[1]
        if sp.control_z_position:
            vz = g.pos_p_z * (sp.position_ned_m[2] - position_ned_m[2]) + vff[2]
        else:
            vz = vff[2]
        vh = math.hypot(vx, vy)
        if vh > g.vel_max_xy_mps:
            k = g.vel_max_xy_mps / vh
            vx *= k
            vy *= k
        vz = _clamp(vz, -g.vel_max_up_mps, g.vel_max_down_mps)
        # Velocity PID -> acceleration setpoint.
        if acceleration_ned_mps2 is None:
            prev = self._prev_vel if self._prev_vel is not None else velocity_ned_mps
            acc_meas = tuple((velocity_ned_mps[k] - prev[k]) / dt_s for k in range(3))
        else:
            acc_meas = acceleration_ned_mps2
        self._prev_vel = velocity_ned_mps
        ex = vx - velocity_ned_mps[0]
        ey = vy - velocity_ned_mps[1]
        ez = vz - velocity_ned_mps[2]
        ii = self.vel_integral_mps2
        aff = sp.acceleration_ned_mps2
        ax = g.vel_p_xy * ex + ii[0] - g.vel_d_xy * acc_meas[0] + aff[0]
        ay = g.vel_p_xy * ey + ii[1] - g.vel_d_xy * acc_meas[1] + aff[1]
        az = g.vel_p_z * ez + ii[2] - g.vel_d_z * acc_meas[2] + aff[2]
        ah = math.hypot(ax, ay)
        if ah > g.acc_max_xy_mps2:
            k = g.acc_max_xy_mps2 / ah
            ax *= k
            ay *= k
        grav = self.gravity_mps2
        # Thrust direction from the horizontal demand (the vertical demand sets the magnitude).
        zf = grav if g.decouple_horizontal_vertical else max(grav - az, 0.1 * grav)
        bz = (-ax, -ay, zf)
        n = math.sqrt(bz[0] * bz[0] + bz[1] * bz[1] + bz[2] * bz[2])
        bz = (bz[0] / n, bz[1] / n, bz[2] / n)
        cos_max = math.cos(g.tilt_max_rad)
        if bz[2] < cos_max:
            # Limit the tilt: keep the horizontal direction, set the angle to tilt_max.
            h = math.hypot(bz[0], bz[1])
            s = math.sin(g.tilt_max_rad)
            bz = (bz[0] / h * s, bz[1] / h * s, cos_max) if h > 0.0 else (0.0, 0.0, 1.0)
        thrust = self.mass_kg * (grav - az) / bz[2]
        t_min = g.thrust_min_frac * self.max_thrust_n
        t_max = g.thrust_max_frac * self.max_thrust_n
        sat_z = 0
        if thrust < t_min:
            thrust, sat_z = t_min, -1
        elif thrust > t_max:
            thrust, sat_z = t_max, 1
        # Integrator with anti-windup: vertical stops when thrust saturates in the error's way.
        if not ((sat_z < 0 and ez > 0.0) or (sat_z > 0 and ez < 0.0)):
            ii[2] = _clamp(ii[2] + g.vel_i_z * ez * dt_s, -grav, grav)
        # Horizontal: tracking anti-windup (PX4, Rundqwist 1990), active only when the produced
        # horizontal acceleration falls short of the demand (tilt or thrust limit).
        a_prod_x = -thrust * bz[0] / self.mass_kg
        a_prod_y = -thrust * bz[1] / self.mass_kg
        if ax * ax + ay * ay > a_prod_x * a_prod_x + a_prod_y * a_prod_y:
            arw = 2.0 / g.vel_p_xy if g.vel_p_xy > 0 else 0.0
            ex_l = ex - arw * (ax - a_prod_x)
            ey_l = ey - arw * (ay - a_prod_y)
        else:
            ex_l, ey_l = ex, ey
        lim_xy = g.acc_max_xy_mps2
        ii[0] = _clamp(ii[0] + g.vel_i_xy * ex_l * dt_s, -lim_xy, lim_xy)
        ii[1] = _clamp(ii[1] + g.vel_i_xy * ey_l * dt_s, -lim_xy, lim_xy)
        q_sp = body_z_to_attitude(bz, sp.yaw_rad)
        self._last_thrust_n = thrust
        self._last_sat = sat_z
        return AttitudeSetpoint(q_sp, thrust, sp.yaw_rate_radps, (vx, vy, vz), (ax, ay, az))


# --- the whole cascade --------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class CascadeGains:
    """Gains of the three loops (defaults: the bandwidth design in the module docstring)."""

    position: PositionGains = field(default_factory=PositionGains)
    attitude: AttitudeGains = field(default_factory=AttitudeGains)
    rate: RateGains = field(default_factory=RateGains)


@dataclass(frozen=True, slots=True)
class CascadeOutput:
    """One cascade step: the command and the intermediate setpoints.

    Attributes:
        thrust_n: collective thrust [N]; torque_frd_nm: body torque FRD [N m].
        rates_sp_frd_radps: body-rate setpoint [rad/s].
        attitude_sp: the position controller's output (None below the position loop).
    """

    thrust_n: float
    torque_frd_nm: Vec3
    rates_sp_frd_radps: Vec3
    attitude_sp: AttitudeSetpoint | None = None


class FlightController:
    """The vehicle's own cascade: entry points at position, attitude and rate level.

    Args:
        config: the vehicle (mass, gravity, inertia, max thrust and torque).
        gains: :class:`CascadeGains`.
    """

    def __init__(self, config: VehicleConfig, gains: CascadeGains | None = None) -> None:
        self.config = config
        self.gains = gains if gains is not None else CascadeGains()
        self.position = PositionController.for_vehicle(config, self.gains.position)
        self.attitude = AttitudeController(self.gains.attitude)
        self.rate = RateController.for_vehicle(config, self.gains.rate)

    def reset(self) -> None:
        """Clear every integrator."""
        self.position.reset()
        self.rate.reset()

    def position_control(self, dt_s: float, state: StateLike, setpoint: PositionSetpoint,
                         acceleration_ned_mps2: Vec3 | None = None) -> CascadeOutput:
        """Full cascade from a position setpoint (AUTO.TAKEOFF / LOITER / LAND, failsafe)."""
        q = state.quat_frd_to_ned
        w, x, y, z = q
        yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)) if _finite(*q) else 0.0
        att = self.position.compute(dt_s, state.position_ned_m, state.velocity_ned_mps, setpoint,
                                    acceleration_ned_mps2, yaw_now_rad=yaw)
        out = self.attitude_control(dt_s, state, att.quat_frd_to_ned, att.thrust_n, att.yaw_rate_ff_radps)
        return CascadeOutput(out.thrust_n, out.torque_frd_nm, out.rates_sp_frd_radps, att)

    def attitude_control(self, dt_s: float, state: StateLike, quat_sp_frd_to_ned: Quat, thrust_n: float,
                         yaw_rate_ff_radps: float = 0.0) -> CascadeOutput:
        """Attitude and rate loops for an attitude setpoint and a thrust [N]."""
        rates_sp = self.attitude.compute(quat_sp_frd_to_ned, state.quat_frd_to_ned, yaw_rate_ff_radps)
        return self.rate_control(dt_s, state, rates_sp, thrust_n)

    def rate_control(self, dt_s: float, state: StateLike, rates_sp_frd_radps: Vec3,
                     thrust_n: float) -> CascadeOutput:
        """Rate loop (SET_ATTITUDE_TARGET path: rates + thrust = throttle * max_thrust_n)."""
        torque = self.rate.compute(rates_sp_frd_radps, state.rates_frd_radps, dt_s)
        t = thrust_n if _isfinite(thrust_n) else 0.0
        t = _clamp(t, 0.0, self.config.max_thrust_n)
        return CascadeOutput(t, torque, rates_sp_frd_radps)
