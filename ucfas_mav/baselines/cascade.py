"""PX4-style cascade baseline: position P, velocity PID, quaternion attitude P, rate PID (NED/FRD).

The structure follows PX4's multicopter stack (PositionControl, AttitudeControl,
RateControl), with reference feed-forward of velocity, acceleration and yaw rate:

    v_sp  = v_d + K_p (x_d - x)                         (clamped: PX4 MPC_*_VEL_MAX)
    a_sp  = a_d + K_v (v_sp - v) + K_vi int(v_sp - v) - K_vd v'
    F     = m (a_sp - g e3)                             (thrust vector, NED [N])
    tilt  : body z setpoint -F/|F|, tilted at most tilt_max from vertical (MPC_TILTMAX_AIR)
    f     = |F|                                          (collective thrust [N])
    q_sp  = body z setpoint + reference yaw (PX4 bodyzToAttitude: y_c = (-sin psi, cos psi, 0))
    w_sp  = K_a 2 imag(q^-1 q_sp)  (reduced-attitude first, yaw mixed with MC_YAW_WEIGHT)
            + yaw-rate feed-forward along the world z axis seen in the body; clamped
    tau   = J (K_r (w_sp - w) + K_ri int(w_sp - w) - K_rd w')

Integrators freeze while the output they feed is saturated (PX4's anti-windup).

Gains (method): linearised about hover, a horizontal axis has the closed loop

    s^5 + K_r s^4 + K_a K_r s^3 + K_a K_r K_v s^2 + K_a K_r (K_v K_p + K_vi) s + K_a K_r K_vi K_p

(rate and velocity D and rate I off), the vertical axis
s^3 + K_v s^2 + (K_v K_p + K_vi) s + K_vi K_p, yaw s^2 + K_r s + K_a K_r. Every
coefficient is a product of the loop gains, so any real pole set with a real solution
of the K_p quadratic is placed exactly: :meth:`CascadeGains.from_poles` puts the
horizontal axes on UC-FAS's {-5, -6, -7, -8} plus the velocity integrator pole
(default -0.5 rad/s), z on UC-FAS's {-4, -5} plus the integrator pole, yaw on {-4, -5}.
Rate I and D (available, PX4 has them for torque offsets and airframe lag) default to 0:
the simulated plant has neither, and the pole match is exact without them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from ucfas_mav.baselines._common import clamp_command, hover_thrust_n, reference_is_finite
from ucfas_mav.params import VehicleParams
from ucfas_mav.types import ControlOutput, Limit, ReferenceSample, Vec3, VehicleState

Quat = tuple[float, float, float, float]
_ZERO: Vec3 = (0.0, 0.0, 0.0)


# --- quaternion helpers (Hamilton, (w, x, y, z), body -> world) ------------------------


def _qmul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def _qconj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def _qnormalize(q: Quat) -> Quat:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def _qcanonical(q: Quat) -> Quat:
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def _quat_from_euler(roll: float, pitch: float, yaw: float) -> Quat:
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def _quat_from_columns(b1: Vec3, b2: Vec3, b3: Vec3) -> Quat:
    """Quaternion of the rotation matrix with columns b1, b2, b3 (Shepperd's method)."""
    m00, m10, m20 = b1
    m01, m11, m21 = b2
    m02, m12, m22 = b3
    tr = m00 + m11 + m22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    return _qnormalize(q)


def _dcm_z(q: Quat) -> Vec3:
    """Third column of the rotation matrix of q (body z axis in the world)."""
    w, x, y, z = q
    return (2.0 * (w * y + x * z), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z)


def _quat_between(u: Vec3, v: Vec3) -> Quat:
    """Shortest-arc unit quaternion rotating unit vector u onto unit vector v."""
    c = (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
    d = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    if d < -1.0 + 1e-9:  # opposite: rotate pi about any axis orthogonal to u
        axis = (0.0, -u[2], u[1]) if abs(u[0]) < 0.9 else (-u[1], u[0], 0.0)
        return _qnormalize((0.0, *axis))
    return _qnormalize((1.0 + d, c[0], c[1], c[2]))


def _rotate_inverse(q: Quat, v: Vec3) -> Vec3:
    """Express a world vector in the body: q^-1 v q."""
    w, x, y, z = q
    x, y, z = -x, -y, -z
    vx, vy, vz = v
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (vx + w * tx + (y * tz - z * ty), vy + w * ty + (z * tx - x * tz), vz + w * tz + (x * ty - y * tx))


# --- gains -----------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class CascadeGains:
    """Gains and limits of the cascade (PX4 parameter in brackets).

    Per NED axis (north, east, down): ``position_p`` [1/s] (MPC_XY_P, MPC_Z_P),
    ``velocity_p`` [1/s] (MPC_XY_VEL_P_ACC), ``velocity_i`` [1/s^2] (MPC_XY_VEL_I_ACC),
    ``velocity_d`` [-] (MPC_XY_VEL_D_ACC).
    Per FRD body axis (roll, pitch, yaw): ``attitude_p`` [1/s] (MC_ROLL_P, ...),
    ``rate_p`` [1/s], ``rate_i`` [1/s^2], ``rate_d`` [-] as angular acceleration per rate
    error (PX4's MC_ROLLRATE_P etc. times max torque / inertia); torque = J * that.

    Attributes:
        yaw_weight: MC_YAW_WEIGHT, share of the yaw error in the quaternion error (0..1].
        tilt_max_rad: MPC_TILTMAX_AIR [rad].
        velocity_max_mps: (horizontal, up, down) velocity setpoint limits [m/s]
            (MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP, MPC_Z_VEL_MAX_DN).
        rate_max_radps: body rate setpoint limits (MC_ROLLRATE_MAX, ...) [rad/s].
        velocity_integral_max_mps2: per-axis bound of the velocity integrator [m/s^2].
        rate_integral_max_radps2: per-axis bound of the rate integrator [rad/s^2].
    """

    position_p: Vec3
    velocity_p: Vec3
    velocity_i: Vec3
    velocity_d: Vec3
    attitude_p: Vec3
    rate_p: Vec3
    rate_i: Vec3 = _ZERO
    rate_d: Vec3 = _ZERO
    yaw_weight: float = 0.4
    tilt_max_rad: float = math.radians(45.0)
    velocity_max_mps: Vec3 = (12.0, 3.0, 1.5)
    rate_max_radps: Vec3 = (math.radians(220.0), math.radians(220.0), math.radians(200.0))
    velocity_integral_max_mps2: float = 5.0
    rate_integral_max_radps2: float = 50.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, (tuple, list)):
                v = tuple(float(x) for x in value)
                if len(v) != 3 or any(not math.isfinite(x) or x < 0.0 for x in v):
                    raise ValueError(f"CascadeGains.{f.name} must be three finite numbers >= 0, got {v}")
                object.__setattr__(self, f.name, v)
            else:
                v = float(value)
                if not math.isfinite(v) or v <= 0.0:
                    raise ValueError(f"CascadeGains.{f.name} must be a finite number > 0, got {value}")
                object.__setattr__(self, f.name, v)
        if self.yaw_weight > 1.0:
            raise ValueError(f"CascadeGains.yaw_weight must be in (0, 1], got {self.yaw_weight}")
        for name in ("position_p", "velocity_p", "attitude_p", "rate_p"):
            if any(x <= 0.0 for x in getattr(self, name)):
                raise ValueError(f"CascadeGains.{name} must be positive, got {getattr(self, name)}")

    @classmethod
    def from_poles(
        cls,
        *,
        xy: tuple[float, float, float, float] = (-5.0, -6.0, -7.0, -8.0),
        z: tuple[float, float] = (-4.0, -5.0),
        yaw: tuple[float, float] = (-4.0, -5.0),
        integrator_pole: float = -0.5,
    ) -> CascadeGains:
        """Gains placing the linearised hover closed-loop poles exactly (see module docstring).

        Args:
            xy: four real negative poles per horizontal axis [rad/s].
            z: two real negative poles of the vertical axis [rad/s].
            yaw: two real negative poles of yaw [rad/s].
            integrator_pole: the extra pole the velocity integrator adds to xy and z
                [rad/s], negative; 0 disables the velocity integrator.

        Raises:
            ValueError: poles not real negative, or no real cascade realises them.
        """
        for name, poles in (("xy", xy), ("z", z), ("yaw", yaw)):
            if any(not math.isfinite(p) or p >= 0.0 for p in poles):
                raise ValueError(f"{name} poles must be negative finite numbers, got {poles}")
        if not math.isfinite(integrator_pole) or integrator_pole > 0.0:
            raise ValueError(f"integrator_pole must be <= 0, got {integrator_pole}")
        use_i = integrator_pole < 0.0
        extra = [integrator_pole] if use_i else []
        c = np.poly(list(xy) + extra)  # monic, highest power first
        if use_i:
            c4, c3, c2, c1, c0 = c[1:]
        else:
            c4, c3, c2, c1 = c[1:]
            c0 = 0.0
        k_r = c4
        k_a = c3 / c4
        k_v = c2 / c3
        kp_xy, ki_xy = _split_position_integral(k_v, c1 / c3, c0 / c3, "xy")
        cz = np.poly(list(z) + extra)
        if use_i:
            kvz, c1z, c0z = cz[1:]
        else:
            kvz, c1z = cz[1:]
            c0z = 0.0
        kp_z, ki_z = _split_position_integral(kvz, c1z, c0z, "z")
        cy = np.poly(list(yaw))
        k_r_yaw = cy[1]
        k_a_yaw = cy[2] / cy[1]
        return cls(
            position_p=(kp_xy, kp_xy, kp_z),
            velocity_p=(k_v, k_v, kvz),
            velocity_i=(ki_xy, ki_xy, ki_z),
            velocity_d=_ZERO,
            attitude_p=(k_a, k_a, k_a_yaw),
            rate_p=(k_r, k_r, k_r_yaw),
        )

    @classmethod
    def matched(cls) -> CascadeGains:
        """Gains matching UC-FAS's paper design poles (plus the velocity integrator at -0.5 rad/s)."""
        return cls.from_poles()

    def characteristic_polynomials(self) -> dict[str, np.ndarray]:
        """Linearised hover closed-loop characteristic polynomials (highest power first).

        Keys: ``north``, ``east`` (degree 5, or 4 without velocity I), ``down`` (3 or 2), ``yaw`` (2).
        Valid with rate I and D and velocity D at zero (the defaults).
        """
        out: dict[str, np.ndarray] = {}
        for i, axis in enumerate(("north", "east")):
            kp, kv, ki = self.position_p[i], self.velocity_p[i], self.velocity_i[i]
            kr, ka = self.rate_p[1 - i], self.attitude_p[1 - i]  # north <-> pitch, east <-> roll
            out[axis] = np.trim_zeros(
                np.array([1.0, kr, ka * kr, ka * kr * kv, ka * kr * (kv * kp + ki), ka * kr * ki * kp]), "b"
            )
        kp, kv, ki = self.position_p[2], self.velocity_p[2], self.velocity_i[2]
        out["down"] = np.trim_zeros(np.array([1.0, kv, kv * kp + ki, ki * kp]), "b")
        out["yaw"] = np.array([1.0, self.rate_p[2], self.rate_p[2] * self.attitude_p[2]])
        return out

    def eigenvalues(self) -> dict[str, np.ndarray]:
        """Roots of :meth:`characteristic_polynomials`, sorted by real part."""
        return {k: np.sort_complex(np.roots(v)) for k, v in self.characteristic_polynomials().items()}

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        return {
            f.name: (list(v) if isinstance(v := getattr(self, f.name), tuple) else v) for f in fields(self)
        }

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> CascadeGains:
        """Inverse of :meth:`to_dict`."""
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in data.items()})  # type: ignore[arg-type]


def _split_position_integral(k_v: float, b: float, c: float, axis: str) -> tuple[float, float]:
    """Solve K_v K_p + K_i = b, K_i K_p = c for (K_p, K_i), the larger K_p (K_i = 0 if c = 0)."""
    if c == 0.0:
        return b / k_v, 0.0
    disc = b * b - 4.0 * k_v * c
    if disc < 0.0:
        raise ValueError(
            f"no real {axis} cascade realises these poles (K_p quadratic has discriminant {disc:.3g}); "
            "move the integrator pole closer to 0"
        )
    kp = (b + math.sqrt(disc)) / (2.0 * k_v)
    return kp, b - k_v * kp


# --- controller --------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class CascadeDiagnostics:
    """Internals of one cascade step.

    Attributes:
        velocity_setpoint_ned_mps: v_sp [m/s] (NED).
        acceleration_setpoint_ned_mps2: a_sp [m/s^2] (NED), after the tilt limit.
        attitude_setpoint_quat: q_sp (w, x, y, z), FRD -> NED.
        rates_setpoint_frd_radps: w_sp [rad/s] (FRD).
        thrust_unsat_n: collective thrust before saturation [N].
        torque_unsat_frd_nm: torque before saturation [N m] (FRD).
        velocity_integral_ned_mps2: velocity integrator state [m/s^2] (NED).
    """

    velocity_setpoint_ned_mps: Vec3
    acceleration_setpoint_ned_mps2: Vec3
    attitude_setpoint_quat: tuple[float, float, float, float]
    rates_setpoint_frd_radps: Vec3
    thrust_unsat_n: float
    torque_unsat_frd_nm: Vec3
    velocity_integral_ned_mps2: Vec3


class CascadeController:
    """PX4-style cascade (implements ``types.Controller``); integrators advance by state time.

    Args:
        params: vehicle parameters (mass, gravity, inertia, thrust and torque limits).
        gains: default :meth:`CascadeGains.matched`.
        max_dt_s: a state time step larger than this (or negative) does not advance the
            integrators or the rate derivative (a gap, a reset, a time jump) [s].
    """

    name = "cascade"

    def __init__(
        self, params: VehicleParams, gains: CascadeGains | None = None, *, max_dt_s: float = 0.1
    ) -> None:
        self.params = params
        self.gains = gains if gains is not None else CascadeGains.matched()
        self.max_dt_s = float(max_dt_s)
        self.reset()

    def reset(self) -> None:
        """Clear integrators and the previous sample."""
        self._vel_int = [0.0, 0.0, 0.0]
        self._rate_int = [0.0, 0.0, 0.0]
        self._last_time_s: float | None = None
        self._last_velocity: Vec3 | None = None
        self._last_rates: Vec3 | None = None
        self._last_limits = Limit.NONE
        self._last_tilt_limited = False

    def to_config(self) -> dict[str, object]:
        """JSON-safe configuration (params and gains)."""
        return {
            "controller": self.name,
            "params": self.params.to_dict(),
            "gains": self.gains.to_dict(),
            "max_dt_s": self.max_dt_s,
        }

    @classmethod
    def from_config(cls, config: dict[str, object]) -> CascadeController:
        """Inverse of :meth:`to_config`."""
        return cls(
            VehicleParams.from_dict(dict(config["params"])),  # type: ignore[arg-type]
            CascadeGains.from_dict(dict(config["gains"])),  # type: ignore[arg-type]
            max_dt_s=float(config["max_dt_s"]),  # type: ignore[arg-type]
        )

    def _fallback(self, state: VehicleState, guard: Limit = Limit.GUARD_NONFINITE) -> ControlOutput:
        """Bounded command when the law cannot be evaluated: hover thrust, rate damping."""
        p = self.params
        hover = hover_thrust_n(p)
        rates = state.rates_frd_radps
        torque = _ZERO
        if all(math.isfinite(w) for w in rates):
            kr, j = self.gains.rate_p, p.inertia_kgm2
            torque = tuple(-j[i] * kr[i] * rates[i] for i in range(3))  # type: ignore[assignment]
        command, limits = clamp_command(p, hover, torque)
        return ControlOutput(command, limits | guard, None)

    def compute(self, state: VehicleState, reference: ReferenceSample) -> ControlOutput:
        """Thrust [N] and FRD torque [N m] for one state (NED/FRD) and reference sample (NED)."""
        if not state.is_finite() or not reference_is_finite(reference):
            return self._fallback(state)
        p, k = self.params, self.gains
        m, g = p.mass_kg, p.gravity_mps2
        dt = 0.0
        if self._last_time_s is not None:
            dt = state.time_s - self._last_time_s
            if not (0.0 < dt <= self.max_dt_s):
                dt = 0.0
        x, v = state.position_ned_m, state.velocity_ned_mps
        xd, vd, ad = reference.position_ned_m, reference.velocity_ned_mps, reference.acceleration_ned_mps2

        # Position P + velocity feed-forward, PX4 velocity limits (horizontal norm, up, down).
        v_sp = [vd[i] + k.position_p[i] * (xd[i] - x[i]) for i in range(3)]
        vh = math.hypot(v_sp[0], v_sp[1])
        if vh > k.velocity_max_mps[0]:
            s = k.velocity_max_mps[0] / vh
            v_sp[0] *= s
            v_sp[1] *= s
        v_sp[2] = min(max(v_sp[2], -k.velocity_max_mps[1]), k.velocity_max_mps[2])

        # Velocity PID + acceleration feed-forward (D on the measured velocity's derivative).
        ev = [v_sp[i] - v[i] for i in range(3)]
        acc_meas = _ZERO
        if dt > 0.0 and self._last_velocity is not None:
            lv = self._last_velocity
            acc_meas = ((v[0] - lv[0]) / dt, (v[1] - lv[1]) / dt, (v[2] - lv[2]) / dt)
        a_sp = [
            ad[i] + k.velocity_p[i] * ev[i] + self._vel_int[i] - k.velocity_d[i] * acc_meas[i]
            for i in range(3)
        ]

        # Thrust vector and tilt limit: F = m (a_sp - g e3), body z setpoint along -F.
        fx, fy, fz = m * a_sp[0], m * a_sp[1], m * (a_sp[2] - g)
        tilt_limited = False
        if fz > -1e-6 * m * g:  # would need thrust pointing down: keep a minimal upward thrust
            fz = -1e-6 * m * g
            tilt_limited = True
        fh = math.hypot(fx, fy)
        max_fh = -fz * math.tan(k.tilt_max_rad)
        if fh > max_fh:
            s = max_fh / fh
            fx, fy = fx * s, fy * s
            tilt_limited = True
        f_norm = math.sqrt(fx * fx + fy * fy + fz * fz)
        thrust_unsat = f_norm
        b3 = (-fx / f_norm, -fy / f_norm, -fz / f_norm)

        # Velocity integrator (PX4 anti-windup: frozen while thrust or tilt saturates).
        if dt > 0.0 and not (tilt_limited or self._last_limits & (Limit.THRUST_HIGH | Limit.THRUST_LOW)):
            lim = k.velocity_integral_max_mps2
            for i in range(3):
                self._vel_int[i] = min(max(self._vel_int[i] + k.velocity_i[i] * ev[i] * dt, -lim), lim)

        # Attitude setpoint from body z and the reference yaw (PX4 bodyzToAttitude).
        psi = reference.yaw_rad
        yc = (-math.sin(psi), math.cos(psi), 0.0)
        b1 = (yc[1] * b3[2] - yc[2] * b3[1], yc[2] * b3[0] - yc[0] * b3[2], yc[0] * b3[1] - yc[1] * b3[0])
        n1 = math.sqrt(b1[0] ** 2 + b1[1] ** 2 + b1[2] ** 2)
        if n1 < 1e-9:  # body z along y_c (90 deg tilt): keep the current heading
            return self._fallback(state, Limit.GUARD_ATTITUDE)
        b1 = (b1[0] / n1, b1[1] / n1, b1[2] / n1)
        b2 = (b3[1] * b1[2] - b3[2] * b1[1], b3[2] * b1[0] - b3[0] * b1[2], b3[0] * b1[1] - b3[1] * b1[0])
        q_sp = _quat_from_columns(b1, b2, b3)

        # Quaternion attitude P (PX4 AttitudeControl::update).
        q = _quat_from_euler(*state.euler_rad)
        e_z, e_z_d = _dcm_z(q), _dcm_z(q_sp)
        q_red = _qmul(_quat_between(e_z, e_z_d), q)
        q_mix = _qcanonical(_qmul(_qconj(q_red), q_sp))
        yw = k.yaw_weight
        qw = min(max(q_mix[0], -1.0), 1.0)
        qz = min(max(q_mix[3], -1.0), 1.0)
        q_sp_mixed = _qmul(q_red, (math.cos(yw * math.acos(qw)), 0.0, 0.0, math.sin(yw * math.asin(qz))))
        q_e = _qcanonical(_qmul(_qconj(q), q_sp_mixed))
        kp_att = (k.attitude_p[0], k.attitude_p[1], k.attitude_p[2] / yw)
        w_sp = [2.0 * q_e[i + 1] * kp_att[i] for i in range(3)]
        ff = _rotate_inverse(q, (0.0, 0.0, reference.yaw_rate_radps))
        for i in range(3):
            w_sp[i] = min(max(w_sp[i] + ff[i], -k.rate_max_radps[i]), k.rate_max_radps[i])

        # Rate PID -> torque.
        w = state.rates_frd_radps
        ew = [w_sp[i] - w[i] for i in range(3)]
        wdot = _ZERO
        if dt > 0.0 and self._last_rates is not None:
            lw = self._last_rates
            wdot = ((w[0] - lw[0]) / dt, (w[1] - lw[1]) / dt, (w[2] - lw[2]) / dt)
        j = p.inertia_kgm2
        torque = tuple(
            j[i] * (k.rate_p[i] * ew[i] + self._rate_int[i] - k.rate_d[i] * wdot[i]) for i in range(3)
        )
        torque = (torque[0], torque[1], torque[2])
        if not (math.isfinite(thrust_unsat) and all(math.isfinite(t) for t in torque)):
            return self._fallback(state)
        command, limits = clamp_command(p, thrust_unsat, torque)
        if dt > 0.0:
            lim = k.rate_integral_max_radps2
            flags = (Limit.TORQUE_X, Limit.TORQUE_Y, Limit.TORQUE_Z)
            for i in range(3):
                if not limits & flags[i]:
                    self._rate_int[i] = min(max(self._rate_int[i] + k.rate_i[i] * ew[i] * dt, -lim), lim)
        self._last_time_s = state.time_s
        self._last_velocity = v
        self._last_rates = w
        self._last_limits = limits
        diag = CascadeDiagnostics(
            velocity_setpoint_ned_mps=(v_sp[0], v_sp[1], v_sp[2]),
            acceleration_setpoint_ned_mps2=(fx / m, fy / m, fz / m + g),
            attitude_setpoint_quat=q_sp,
            rates_setpoint_frd_radps=(w_sp[0], w_sp[1], w_sp[2]),
            thrust_unsat_n=thrust_unsat,
            torque_unsat_frd_nm=torque,
            velocity_integral_ned_mps2=(self._vel_int[0], self._vel_int[1], self._vel_int[2]),
        )
        return ControlOutput(command, limits, diag)
