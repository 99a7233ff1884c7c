"""The UC-FAS tracking controller of the seed paper, at MAVLink frames on its boundary.

Boundary (``types.Controller``): a :class:`~ucfas_mav.core.types.VehicleState` (NED position
and velocity, Z-Y-X Euler angles of the FRD body, FRD body rates) and a
:class:`~ucfas_mav.core.types.ReferenceSample` (NED position and derivatives 1-4, yaw and
derivatives 1-2) in; a :class:`~ucfas_mav.core.types.Command` (collective thrust [N], FRD
body torques [N m]) out. Inside, everything is in the paper's z-up model frame
(:mod:`ucfas_mav.core.frames`: ``y_m = -y_E, z_m = -z_D, theta_m = -theta, psi_m = -psi,
q_m = -q, r_m = -r``; torque back to FRD ``(tau_x, -tau_y, -tau_z)``). The hot path
inlines these sign flips (tests/test_controller_consistency.py checks them against
frames.py) and uses plain floats only: about 13 us per call here
(benchmarks/bench_controller.py).

Tracking law (paper eq. "tracking controller"), errors ``e = state - reference``::

    u0 = -A0 [zbar, zbar'] + g + z*''                      [m/s^2]
    u0' = -A0 [zbar', zbar''] + z*''',  zbar'' = u0 - g - z*''        (analytic, from z'' = u0 - g)
    u0'' = -A0 [zbar'', zbar'''] + z*'''', zbar''' = u0' - z*'''
    x'' = u0 f_x,  x''' = u0' f_x + u0 Gamma_x Phi'            (model, not measured)
    u1 = -A1 [psibar, psibar'] + psi*''   (psibar wrapped to [-pi, pi))  [rad/s^2]
    u2 = -G_X^-1 (A2 Xbar^(0..3) + g_X - X*^(4))               [rad/s^2]
    ubar = (u2_1, u2_2, u1)  ->  torques by the inverse input transformation
    T = m u0 / (cos(phi) cos(theta))

With the exact model and full state the errors obey the designed linear ODEs
(``UCFASGains``). With :class:`IntegralAction` the three loops gain an integral state
each (z and yaw 3rd order, x and y 5th order), still linear with assignable poles while
engaged and inside its correction bands (anti-windup: see :class:`IntegralAction`).

With a :class:`~ucfas_mav.control.observer.DisturbanceObserver` (``observer=``) the force
and torque estimates enter the law (derivation in observer.py): ``u0`` and its derivatives
subtract the vertical estimate and its rate, the model's ``x''`` and ``x'''`` add the
horizontal ones, and the torque subtracts ``J d_w``; the closed loop is the designed one plus
the observer's poles. A known motor lag or command delay in the vehicle parameters
(``motor_time_constant_s``, ``command_latency_s``) switches to the compensated path
(compensation.py): the state is predicted over the delay, the law runs there, and the thrust
and torques lead the lag.

Domain guard (``compute`` never raises and never returns a non-finite command):

* ``Limit.GUARD_NONFINITE``: any non-finite number in the state, the reference, or an
  intermediate result (including overflow of absurd magnitudes, about 1e300).
* ``Limit.GUARD_ATTITUDE``: ``|roll|`` or ``|pitch|`` (wrapped to [-pi, pi)) above
  ``attitude_limit_rad`` (default 85 deg): M and G_X are singular at 90 deg.
* ``Limit.GUARD_U0``: the law's ``u0 <= u0_floor_mps2`` (default 0.05 g): G_X is singular
  at u0 = 0 and the vehicle cannot pull down.

Fallback command (bounded, documented): thrust = the weight ``m g`` clipped to the
thrust limits (for ``GUARD_U0``: ``m u0_floor / (cos(phi) cos(theta))`` clipped, so
the vehicle keeps descending towards the reference at nearly free fall), and a levelling
PD torque in FRD ``tau = -J (kp (roll, pitch, 0) + kd (p, q, r))`` (``kp =
fallback_kp_radps2``, ``kd = fallback_kd_radps``), clipped to the torque limits; an axis
whose PD value is not finite gets 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ucfas_mav.control._ucfas_terms import heading_frame_terms as _heading_frame_terms
from ucfas_mav.control._ucfas_terms import input_inversion as _input_inversion
from ucfas_mav.control._ucfas_terms import model_frame_terms as _model_frame_terms
from ucfas_mav.control.compensation import ActuatorModel, shift_reference
from ucfas_mav.control.observer import DisturbanceObserver, discrete_gains
from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.frames import wrap_pi
from ucfas_mav.core.gains import GainDesignError, UCFASGains, gains_from_poles, hurwitz
from ucfas_mav.core.kinematics import CONVENTIONS
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.rigid_body import RigidBody
from ucfas_mav.core.types import (
    Command,
    ControlOutput,
    Limit,
    ReferenceSample,
    Vec2,
    Vec3,
    VehicleState,
    control_output,
)

__all__ = [
    "ControllerConfigError",
    "DisturbanceObserver",
    "IntegralAction",
    "UCFASController",
    "UCFASDiagnostics",
]

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_isfinite = math.isfinite
_sin = math.sin
_cos = math.cos

_T_LO = int(Limit.THRUST_LOW)
_T_HI = int(Limit.THRUST_HIGH)
_Q_X = int(Limit.TORQUE_X)
_Q_Y = int(Limit.TORQUE_Y)
_Q_Z = int(Limit.TORQUE_Z)
#: Limit members for every saturation combination, indexed by the int value (IntFlag() is slow).
_SAT_FLAGS: tuple[Limit, ...] = tuple(Limit(i) for i in range((_T_LO | _T_HI | _Q_X | _Q_Y | _Q_Z) + 1))
#: A state-time gap beyond which the compensation forgets the commands in flight [s].
MAX_ACTUATOR_GAP_S = 0.5
_SAT_MASK = _T_LO | _T_HI | _Q_X | _Q_Y | _Q_Z
_ZERO3 = (0.0, 0.0, 0.0)
_ALL_FLAGS: tuple[Limit, ...] = tuple(Limit(i) for i in range(int(max(Limit)) * 2))

CONFIG_TYPE = "UCFASController"
CONFIG_VERSION = 1


class ControllerConfigError(UcfasError, ValueError):
    """A controller configuration (``from_config`` input or constructor argument) is invalid."""


def _row(name: str, values: object, length: int) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)  # type: ignore[attr-defined]
    except (TypeError, ValueError) as exc:
        raise GainDesignError(f"{name} must be {length} numbers, got {values!r}") from exc
    if len(out) != length or not all(math.isfinite(v) for v in out):
        raise GainDesignError(
            f"{name} must be {length} finite numbers [a0 ... a{length - 1}], got {values!r}"
        )
    if not hurwitz(out):
        raise GainDesignError(f"{name} gains {out} are not Hurwitz: the closed loop would be unstable")
    return out


def _poly_times_root(row: tuple[float, ...], pole: float) -> tuple[float, ...]:
    """Paper-order row of ``(s - pole) * (s^m + a_{m-1} s^(m-1) + ... + a0)``."""
    coeffs = np.polymul([1.0, -pole], [1.0, *reversed(row)])  # highest power first
    return tuple(float(c) for c in reversed(coeffs[1:]))


@dataclass(frozen=True, slots=True)
class IntegralAction:
    """Integral action for the three UC-FAS loops (option of :class:`UCFASController`).

    Each loop gains the integral ``xi`` of its error; the closed loops become

        z:   xi''' + b2 xi'' + b1 xi' + b0 xi = 0         (xi' = zbar; row z = [b0, b1, b2])
        yaw: same with psibar (wrapped)                    (row yaw)
        x, y: xi^(5) + c4 xi^(4) + ... + c0 xi = 0          (xi' = xbar; rows x, y, 5 entries)

    so a constant model mismatch (mass, thrust scale, a constant force) leaves no steady
    error. The rows here replace the matching rows of :class:`UCFASGains`. Defaults: the
    paper's poles plus one integral pole at -2 1/s (``IntegralAction.augment``).

    Integration: once per ``compute`` call, trapezoidal, over ``dt = state.time_s -
    previous time_s``. First call: dt = 0. Time going backwards: dt = 0 and the time
    base restarts. Gaps longer than ``max_dt_s`` are clamped to ``max_dt_s``.

    Anti-windup (the law is written as the plain UC-FAS law of ``gains`` plus a
    correction ``c = row . [xi, e, e', ...] - plain_row . [e, e', ...]`` per loop):

    * Engaged (every position error ``|e| <= engage_position_m``, ``|yaw error| <=
      engage_yaw_rad``, and the previous command neither saturated nor guarded): xi
      integrates and ``c`` follows the augmented design; if ``|c|`` would leave its band
      it is clipped to the band and xi is back-calculated so that ``c`` is exactly the
      bound (no wind-up). Bands: z ``z_limit_mps2``, yaw ``yaw_limit_radps2``, x and y
      ``xy_limit_mps2 * gains.x[2]`` (resp. ``y[2]``): the acceleration offset it stands
      for. Inside the bands the closed loop is the designed linear one.
    * Otherwise (large transient, saturation, guard): nothing integrates, ``c`` is held at
      its last value (0 at the start) and xi is back-calculated to match it, so the
      command is the plain law plus a constant bounded offset, and re-engaging is bumpless.

    Why: the augmented rows carry larger proportional and derivative gains than the plain
    rows (with the default integral pole -2 1/s about twice the x gains); applied to a
    large initial error under motor lag that extra gain tumbled the vehicle although plain
    UC-FAS recovers (the bench's ``large-error`` case with 30 ms lag).

    Attributes:
        z, yaw: 3-entry rows [1/s^3, 1/s^2, 1/s].
        x, y: 5-entry rows.
        max_dt_s: longest integration step [s].
        z_limit_mps2, yaw_limit_radps2, xy_limit_mps2: correction bands [m/s^2, rad/s^2,
            m/s^2] (see above; default 3 each: up to 30 % weight mismatch).
        engage_position_m, engage_yaw_rad: error band of engagement [m, rad] (default 0.5, 0.5).
    """

    z: tuple[float, float, float] = (40.0, 38.0, 11.0)
    yaw: tuple[float, float, float] = (40.0, 38.0, 11.0)
    x: tuple[float, float, float, float, float] = (3360.0, 3812.0, 1568.0, 303.0, 28.0)
    y: tuple[float, float, float, float, float] = (3360.0, 3812.0, 1568.0, 303.0, 28.0)
    max_dt_s: float = 0.05
    z_limit_mps2: float = 3.0
    yaw_limit_radps2: float = 3.0
    xy_limit_mps2: float = 3.0
    engage_position_m: float = 0.5
    engage_yaw_rad: float = 0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "z", _row("integral z", self.z, 3))
        object.__setattr__(self, "yaw", _row("integral yaw", self.yaw, 3))
        object.__setattr__(self, "x", _row("integral x", self.x, 5))
        object.__setattr__(self, "y", _row("integral y", self.y, 5))
        for name in ("max_dt_s", "z_limit_mps2", "yaw_limit_radps2", "xy_limit_mps2", "engage_position_m",
                     "engage_yaw_rad"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
                raise GainDesignError(f"IntegralAction.{name} must be a positive finite number, got {v!r}")
            object.__setattr__(self, name, float(v))

    @classmethod
    def augment(cls, gains: UCFASGains, pole: float = -2.0, **limits: float) -> IntegralAction:
        """Keep ``gains``' poles and add one real integral pole ``pole`` [1/s] (< 0) to each loop."""
        if not (math.isfinite(pole) and pole < 0):
            raise GainDesignError(f"integral pole must be negative and finite, got {pole!r}")
        return cls(
            z=_poly_times_root(gains.z, pole),  # type: ignore[arg-type]
            yaw=_poly_times_root(gains.yaw, pole),  # type: ignore[arg-type]
            x=_poly_times_root(gains.x, pole),  # type: ignore[arg-type]
            y=_poly_times_root(gains.y, pole),  # type: ignore[arg-type]
            **limits,
        )

    @classmethod
    def from_poles(
        cls, *, z: list[complex], yaw: list[complex], x: list[complex], y: list[complex] | None = None,
        **limits: float,
    ) -> IntegralAction:
        """Rows placing the augmented loops' poles [1/s]: 3 for z and yaw, 5 for x and y (lemma)."""
        y = x if y is None else y
        for name, poles, n in (("z", z, 3), ("yaw", yaw, 3), ("x", x, 5), ("y", y, 5)):
            if len(poles) != n:
                raise GainDesignError(f"integral {name} needs {n} poles, got {len(poles)}")
        return cls(
            z=gains_from_poles(z).row,  # type: ignore[arg-type]
            yaw=gains_from_poles(yaw).row,  # type: ignore[arg-type]
            x=gains_from_poles(x).row,  # type: ignore[arg-type]
            y=gains_from_poles(y).row,  # type: ignore[arg-type]
            **limits,
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe plain form."""
        return {
            "z": list(self.z), "yaw": list(self.yaw), "x": list(self.x), "y": list(self.y),
            "max_dt_s": self.max_dt_s, "z_limit_mps2": self.z_limit_mps2,
            "yaw_limit_radps2": self.yaw_limit_radps2, "xy_limit_mps2": self.xy_limit_mps2,
            "engage_position_m": self.engage_position_m, "engage_yaw_rad": self.engage_yaw_rad,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> IntegralAction:
        """Inverse of :meth:`to_dict` (unknown keys are an error)."""
        if not isinstance(data, dict):
            raise ControllerConfigError(f"integral must be a mapping, got {type(data).__name__}")
        known = set(cls.__dataclass_fields__)
        unknown = set(data) - known
        if unknown:
            raise ControllerConfigError(f"unknown integral key(s): {', '.join(sorted(unknown))}")
        return cls(**data)


@dataclass(slots=True)
class UCFASDiagnostics:
    """Internals of one UC-FAS step (model frame: world z up, body z along thrust). Read-only by convention.

    Attributes:
        u0, u0_dot, u0_ddot: virtual input ``u0 = (T/m) cos(phi) cos(theta)`` and its
            analytic derivatives [m/s^2, m/s^3, m/s^4].
        u1: yaw virtual input ``psi''`` [rad/s^2].
        u2: roll/pitch virtual inputs ``(phi'', theta'')`` [rad/s^2].
        det_gx: ``det G_X = u0^2 / (cos^3(theta) cos^2(phi))`` [m^2/(s^4 rad^2)].
        thrust_unsat_n: thrust before saturation [N].
        torque_unsat_frd_nm: FRD torques before saturation [N m].
        accel_model_mps2: model-predicted ``(x'', y'')`` [m/s^2] (model frame).
        jerk_model_mps3: model-predicted ``(x''', y''')`` [m/s^3] (model frame).
        integral_z_m_s, integral_yaw_rad_s: integral states (0 without integral action).
        integral_xy_m_s: x, y integral states, model frame [m s].
        dt_s: integration step used this call [s] (0 without integral action).
        integral_engaged: 1 when the integral action was engaged this call (inside the
            error band, previous command neither saturated nor guarded), else 0.
        disturbance_accel_ned_mps2, disturbance_accel_rate_ned_mps3: the observer's force
            estimate ``d_v`` and its rate [m/s^2, m/s^3, NED] (0 without an observer).
        disturbance_angular_accel_frd_radps2: the observer's torque estimate ``d_w``
            [rad/s^2, FRD] (0 without an observer).

    In a fallback (guard flag set) the UC-FAS terms are 0 and the ``*_unsat`` fields hold
    the fallback command before clipping; every field is always finite.
    """

    u0: float
    u0_dot: float
    u0_ddot: float
    u1: float
    u2: Vec2
    det_gx: float
    thrust_unsat_n: float
    torque_unsat_frd_nm: Vec3
    accel_model_mps2: Vec2 = (0.0, 0.0)
    jerk_model_mps3: Vec2 = (0.0, 0.0)
    integral_z_m_s: float = 0.0
    integral_yaw_rad_s: float = 0.0
    integral_xy_m_s: Vec2 = (0.0, 0.0)
    dt_s: float = 0.0
    integral_engaged: int = 0
    disturbance_accel_ned_mps2: Vec3 = (0.0, 0.0, 0.0)
    disturbance_accel_rate_ned_mps3: Vec3 = (0.0, 0.0, 0.0)
    disturbance_angular_accel_frd_radps2: Vec3 = (0.0, 0.0, 0.0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe plain form (lists for vectors)."""
        return {
            "u0": self.u0, "u0_dot": self.u0_dot, "u0_ddot": self.u0_ddot, "u1": self.u1,
            "u2": list(self.u2), "det_gx": self.det_gx, "thrust_unsat_n": self.thrust_unsat_n,
            "torque_unsat_frd_nm": list(self.torque_unsat_frd_nm),
            "accel_model_mps2": list(self.accel_model_mps2), "jerk_model_mps3": list(self.jerk_model_mps3),
            "integral_z_m_s": self.integral_z_m_s, "integral_yaw_rad_s": self.integral_yaw_rad_s,
            "integral_xy_m_s": list(self.integral_xy_m_s), "dt_s": self.dt_s,
            "integral_engaged": self.integral_engaged,
            "disturbance_accel_ned_mps2": list(self.disturbance_accel_ned_mps2),
            "disturbance_accel_rate_ned_mps3": list(self.disturbance_accel_rate_ned_mps3),
            "disturbance_angular_accel_frd_radps2": list(self.disturbance_angular_accel_frd_radps2),
        }


def _positive(name: str, value: object) -> float:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not ok or not math.isfinite(value) or value <= 0:  # type: ignore[arg-type]
        raise ControllerConfigError(f"{name} must be a positive finite number, got {value!r}")
    return float(value)


@dataclass
class _IntegralState:
    t_prev: float | None = None
    freeze: bool = False
    engaged: bool = False
    c_held: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])  # z, yaw, x, y corrections
    e_prev: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])  # z, yaw, x, y
    xi: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0, 0.0])


@dataclass
class _ObserverState:
    t_prev: float | None = None
    frozen: bool = True
    hold_t0: float | None = None  # when the current freeze (saturation, guard) began
    # posterior per axis: velocity NED (0-2) then body rates FRD (3-5)
    y: list[float] = field(default_factory=lambda: [0.0] * 6)
    d: list[float] = field(default_factory=lambda: [0.0] * 6)
    d1: list[float] = field(default_factory=lambda: [0.0] * 6)
    # mean model acceleration over the interval ahead (NED, then FRD angular), for a step h_next
    a: tuple[float, ...] = (0.0,) * 6
    h: float = -1.0  # step of the cached discrete gains
    h_next: float = 0.004  # the step expected next: the last one seen
    gains: tuple[float, ...] = (0.0,) * 6


def _observer_update(ost: _ObserverState, k: tuple, t: float, vx: float, vy: float, vz: float, p: float,
                     q: float, r: float) -> tuple[list[float], list[float], list[float]]:
    """Posterior (y, d, d1) of the discrete observer (observer.py) at t; nothing is stored but the gains."""
    ptr, prot, amax, jmax, wamax, wjmax, max_dt, max_hold = k
    h = -1.0 if ost.t_prev is None else t - ost.t_prev
    if ost.frozen or not 0.0 < h <= max_dt:
        if ost.hold_t0 is not None and t - ost.hold_t0 > max_hold:  # held too long: drop it
            return [vx, vy, vz, p, q, r], [0.0] * 6, [0.0] * 6
        return [vx, vy, vz, p, q, r], ost.d, ost.d1
    if h != ost.h:
        ost.gains = discrete_gains(ptr, h) + discrete_gains(prot, h)
        ost.h = h
    l1, l2, l3, m1, m2, m3 = ost.gains
    hh = 0.5 * h
    ost.h_next = h
    a0, a1, a2, w0, w1, w2 = ost.a
    y0, y1, y2, y3, y4, y5 = ost.y
    d0, d1, d2, d3, d4, d5 = ost.d
    e0, e1, e2, e3, e4, e5 = ost.d1
    n0 = vx - (y0 + h * (a0 + d0 + hh * e0))
    y0 = vx + (l1 - 1.0) * n0
    d0 = d0 + h * e0 + l2 * n0
    d0 = amax if d0 > amax else (-amax if d0 < -amax else d0)
    e0 = e0 + l3 * n0
    e0 = jmax if e0 > jmax else (-jmax if e0 < -jmax else e0)
    n1 = vy - (y1 + h * (a1 + d1 + hh * e1))
    y1 = vy + (l1 - 1.0) * n1
    d1 = d1 + h * e1 + l2 * n1
    d1 = amax if d1 > amax else (-amax if d1 < -amax else d1)
    e1 = e1 + l3 * n1
    e1 = jmax if e1 > jmax else (-jmax if e1 < -jmax else e1)
    n2 = vz - (y2 + h * (a2 + d2 + hh * e2))
    y2 = vz + (l1 - 1.0) * n2
    d2 = d2 + h * e2 + l2 * n2
    d2 = amax if d2 > amax else (-amax if d2 < -amax else d2)
    e2 = e2 + l3 * n2
    e2 = jmax if e2 > jmax else (-jmax if e2 < -jmax else e2)
    n3 = p - (y3 + h * (w0 + d3 + hh * e3))
    y3 = p + (m1 - 1.0) * n3
    d3 = d3 + h * e3 + m2 * n3
    d3 = wamax if d3 > wamax else (-wamax if d3 < -wamax else d3)
    e3 = e3 + m3 * n3
    e3 = wjmax if e3 > wjmax else (-wjmax if e3 < -wjmax else e3)
    n4 = q - (y4 + h * (w1 + d4 + hh * e4))
    y4 = q + (m1 - 1.0) * n4
    d4 = d4 + h * e4 + m2 * n4
    d4 = wamax if d4 > wamax else (-wamax if d4 < -wamax else d4)
    e4 = e4 + m3 * n4
    e4 = wjmax if e4 > wjmax else (-wjmax if e4 < -wjmax else e4)
    n5 = r - (y5 + h * (w2 + d5 + hh * e5))
    y5 = r + (m1 - 1.0) * n5
    d5 = d5 + h * e5 + m2 * n5
    d5 = wamax if d5 > wamax else (-wamax if d5 < -wamax else d5)
    e5 = e5 + m3 * n5
    e5 = wjmax if e5 > wjmax else (-wjmax if e5 < -wjmax else e5)
    return [y0, y1, y2, y3, y4, y5], [d0, d1, d2, d3, d4, d5], [e0, e1, e2, e3, e4, e5]


def _observer_commit(
    ost: _ObserverState, t: float, y: list[float], d: list[float], d1: list[float], sp: float, cp: float,
    st: float, ct: float, ss: float, cs: float, p: float, q: float, r: float, thrust: float, tx: float,
    ty: float, tz: float, saturated: bool, k: tuple,
) -> None:
    """Store the posterior and the model accelerations of the interval ahead (observer.py).

    ``sp, cp, st, ct, ss, cs``: sines and cosines of the NED/FRD Z-Y-X roll, pitch, yaw;
    ``p, q, r`` FRD rates; the command (thrust [N], FRD torques [N m]) held from ``t`` on.
    """
    mass, g, jx, jy, jz = k
    ost.t_prev = t
    if saturated:
        ost.frozen = True
        if ost.hold_t0 is None:
            ost.hold_t0 = t
    else:
        ost.frozen = False
        ost.hold_t0 = None
    ost.y = y
    ost.d = d
    ost.d1 = d1
    # R = Rz(psi) Ry(theta) Rx(phi); b3 = R e3 and its derivatives with the thrust held
    c13 = cp * st
    r13 = c13 * cs + sp * ss
    r23 = c13 * ss - sp * cs
    r33 = cp * ct
    r11 = ct * cs
    r21 = ct * ss
    r31 = -st
    spt = sp * st
    r12 = spt * cs - cp * ss
    r22 = spt * ss + cp * cs
    r32 = sp * ct
    kt = thrust / mass
    aw1 = (tx - (jz - jy) * q * r) / jx
    aw2 = (ty - (jx - jz) * r * p) / jy
    aw3 = (tz - (jy - jx) * p * q) / jz
    # the body's angular acceleration (model + torque estimate) tilts the thrust
    at1 = aw1 + d[3]
    at2 = aw2 + d[4]
    at3 = aw3 + d[5]
    n1 = r * p + at2
    n2 = r * q - at1
    n3 = -(p * p + q * q)
    hn = 0.5 * ost.h_next
    hn3 = ost.h_next * ost.h_next / 6.0
    # mean over the next step: a + h/2 a' + h^2/6 a'' (thrust held), w' + h/2 w''
    ost.a = (
        -kt * (r13 + hn * (r11 * q - r12 * p) + hn3 * (r11 * n1 + r12 * n2 + r13 * n3)),
        -kt * (r23 + hn * (r21 * q - r22 * p) + hn3 * (r21 * n1 + r22 * n2 + r23 * n3)),
        g - kt * (r33 + hn * (r31 * q - r32 * p) + hn3 * (r31 * n1 + r32 * n2 + r33 * n3)),
        aw1 - hn * (jz - jy) * (at2 * r + q * at3) / jx,
        aw2 - hn * (jx - jz) * (at3 * p + r * at1) / jy,
        aw3 - hn * (jy - jx) * (at1 * q + p * at2) / jz,
    )


class UCFASController:
    """The paper's UC-FAS tracking controller (implements ``types.Controller``).

    Args:
        params: vehicle parameters (mass, gravity, inertia, thrust and torque limits).
        gains: gain rows of the z, yaw, x, y loops (default: the paper's).
        kinematics: Euler-rate convention: ``"zyx"`` (physical, default) or
            ``"as-printed"`` (the paper's printed (a2) matrix; only for reproducing the
            paper's equations, not for a physical vehicle).
        integral: optional :class:`IntegralAction` (its rows replace the gains' rows).
        observer: optional :class:`~ucfas_mav.control.observer.DisturbanceObserver`: force
            and torque estimates enter the law (exclusive with ``integral``).
        attitude_limit_rad: roll/pitch magnitude beyond which the attitude guard takes
            over [rad], in (0, pi/2); default 85 deg.
        u0_floor_mps2: smallest ``u0`` the law may use [m/s^2] (> 0); default 0.05 g.
        fallback_kp_radps2, fallback_kd_radps: levelling PD of the fallback command
            [1/s^2, 1/s] (default 36, 12: natural frequency 6 rad/s, critically damped).

    Raises:
        ControllerConfigError / GainDesignError: invalid arguments or non-Hurwitz gains.
    """

    def __init__(
        self,
        params: VehicleParams,
        gains: UCFASGains = UCFASGains.paper(),  # noqa: B008 - immutable
        *,
        kinematics: Literal["zyx", "as-printed"] = "zyx",
        integral: IntegralAction | None = None,
        observer: DisturbanceObserver | None = None,
        attitude_limit_rad: float = math.radians(85.0),
        u0_floor_mps2: float | None = None,
        fallback_kp_radps2: float = 36.0,
        fallback_kd_radps: float = 12.0,
    ) -> None:
        if not isinstance(params, VehicleParams):
            raise ControllerConfigError(f"params must be a VehicleParams, got {type(params).__name__}")
        if not isinstance(gains, UCFASGains):
            raise ControllerConfigError(f"gains must be a UCFASGains, got {type(gains).__name__}")
        if kinematics not in CONVENTIONS:
            raise ControllerConfigError(f"kinematics must be 'zyx' or 'as-printed', got {kinematics!r}")
        if integral is not None and not isinstance(integral, IntegralAction):
            raise ControllerConfigError(
                f"integral must be an IntegralAction or None, got {type(integral).__name__}"
            )
        if observer is not None and not isinstance(observer, DisturbanceObserver):
            raise ControllerConfigError(
                f"observer must be a DisturbanceObserver or None, got {type(observer).__name__}"
            )
        if observer is not None and integral is not None:
            raise ControllerConfigError("integral action and the disturbance observer are exclusive")
        if not gains.is_stable():
            raise GainDesignError(f"gains {gains} are not Hurwitz: the closed loop would be unstable")
        lim = _positive("attitude_limit_rad", attitude_limit_rad)
        if lim >= 0.5 * math.pi:
            raise ControllerConfigError(f"attitude_limit_rad must be below pi/2, got {lim!r}")
        floor = 0.05 * params.gravity_mps2 if u0_floor_mps2 is None else u0_floor_mps2
        self.params = params
        self.gains = gains
        self.kinematics = kinematics
        self.integral = integral
        self.observer = observer
        self.attitude_limit_rad = lim
        self.u0_floor_mps2 = _positive("u0_floor_mps2", floor)
        self.fallback_kp_radps2 = _positive("fallback_kp_radps2", fallback_kp_radps2)
        self.fallback_kd_radps = _positive("fallback_kd_radps", fallback_kd_radps)
        self.name = "ucfas-i" if integral is not None else ("ucfas-dob" if observer is not None else "ucfas")
        # Hot-path constants.
        self._m = params.mass_kg
        self._g = params.gravity_mps2
        self._jx, self._jy, self._jz = params.inertia_kgm2
        self._tmin, self._tmax = params.thrust_min_n, params.thrust_max_n
        self._qx, self._qy, self._qz = params.torque_max_nm
        self._printed = kinematics == "as-printed"
        self._kz = gains.z
        self._kpsi = gains.yaw
        self._kx = gains.x
        self._ky = gains.y
        if integral is not None:
            # band of the integral correction to the plain law, in each loop's output unit
            self._c_max = (
                integral.z_limit_mps2,
                integral.yaw_limit_radps2,
                integral.xy_limit_mps2 * gains.x[2],
                integral.xy_limit_mps2 * gains.y[2],
            )
        self._ist = _IntegralState()
        self._ost = _ObserverState()
        #: (d_v, d1_v, d_w) to use instead of the observer's (closed-loop analysis only): NED, FRD.
        self._obs_inject: tuple[float, ...] | None = None
        if observer is not None:
            self._obs_k = (
                observer.translation_poles, observer.rotation_poles, observer.max_accel_mps2,
                observer.max_jerk_mps3, observer.max_angular_accel_radps2, observer.max_angular_jerk_radps3,
                observer.max_dt_s, observer.max_hold_s,
            )
            self._obs_m = (self._m, self._g, self._jx, self._jy, self._jz)
        # Known actuator lag / delay (VehicleParams): the compensated path (compensation.py)
        self._compensated = params.motor_time_constant_s > 0.0 or params.command_latency_s > 0.0
        if self._compensated:
            hover = min(max(self._m * self._g, self._tmin), self._tmax)
            idle = (hover, 0.0, 0.0, 0.0)
            self._act = ActuatorModel(params.motor_time_constant_s, params.command_latency_s, idle)
            self._body = RigidBody(self._m, params.inertia_kgm2, self._g)
        self._reset_compensation()
        self._k = (
            self._g, self._m, self._jx, self._jy, self._jz, self._tmin, self._tmax, self._qx, self._qy,
            self._qz, self.u0_floor_mps2, lim, self._printed,
        )
        if not self._compensated:
            self.compute = self._compute  # type: ignore[method-assign]

    def __repr__(self) -> str:
        return (
            f"UCFASController(mass_kg={self.params.mass_kg!r}, gains={self.gains!r}, "
            f"kinematics={self.kinematics!r}, integral={self.integral!r}, observer={self.observer!r})"
        )

    # --- types.Controller ----------------------------------------------------------------

    def reset(self) -> None:
        """Forget the integral and observer states and the time base."""
        self._ist = _IntegralState()
        self._ost = _ObserverState()
        self._reset_compensation()

    def _reset_compensation(self) -> None:
        if self._compensated:
            self._act.reset()
            self._torque_prev: tuple[float, Vec3] | None = None
            self._t_prev_comp: float | None = None
            self._h_comp = 0.004

    def compute(self, state: VehicleState, reference: ReferenceSample) -> ControlOutput:
        """Thrust [N] and FRD torques [N m] for ``state`` tracking ``reference``; never raises.

        Without lag or delay compensation each instance's ``compute`` is bound to the law
        itself in ``__init__`` (one Python call less per step, about 1 % of it); this method
        is what the class offers and what a compensated controller runs.
        """
        try:
            if self._compensated:
                return self._compute_compensated(state, reference)
            return self._compute(state, reference)
        except Exception:  # compute() must never raise: bounded fallback instead
            return self._fallback_safe(state, Limit.GUARD_NONFINITE)

    # --- configuration ------------------------------------------------------------------

    def to_config(self) -> dict[str, Any]:
        """JSON-safe configuration; ``from_config(json.loads(json.dumps(c)))`` rebuilds it bit-identically."""
        return {
            "type": CONFIG_TYPE,
            "version": CONFIG_VERSION,
            "params": self.params.to_dict(),
            "gains": self.gains.to_dict(),
            "kinematics": self.kinematics,
            "integral": None if self.integral is None else self.integral.to_dict(),
            "observer": None if self.observer is None else self.observer.to_dict(),
            "attitude_limit_rad": self.attitude_limit_rad,
            "u0_floor_mps2": self.u0_floor_mps2,
            "fallback_kp_radps2": self.fallback_kp_radps2,
            "fallback_kd_radps": self.fallback_kd_radps,
        }

    @classmethod
    def from_config(cls, config: dict[str, Any]) -> UCFASController:
        """Rebuild a controller from :meth:`to_config` output (bad config: :class:`ControllerConfigError`)."""
        if not isinstance(config, dict):
            raise ControllerConfigError(f"controller config must be a mapping, got {type(config).__name__}")
        if config.get("type") != CONFIG_TYPE:
            raise ControllerConfigError(f"not a {CONFIG_TYPE} config (type={config.get('type')!r})")
        if config.get("version") != CONFIG_VERSION:
            raise ControllerConfigError(f"unsupported {CONFIG_TYPE} config version {config.get('version')!r}")
        known = {"type", "version", "params", "gains", "kinematics", "integral", "attitude_limit_rad",
                 "u0_floor_mps2", "fallback_kp_radps2", "fallback_kd_radps"}
        optional = {"observer"}  # absent from logs written before the observer existed
        unknown = set(config) - known - optional
        if unknown:
            raise ControllerConfigError(f"unknown controller config key(s): {', '.join(sorted(unknown))}")
        missing = known - set(config)
        if missing:
            raise ControllerConfigError(f"missing controller config key(s): {', '.join(sorted(missing))}")
        try:
            params = VehicleParams.from_dict(config["params"])
            gains = UCFASGains.from_dict(config["gains"])
            integral = None if config["integral"] is None else IntegralAction.from_dict(config["integral"])
            obs = config.get("observer")
            observer = None if obs is None else DisturbanceObserver.from_dict(obs)
            return cls(
                params, gains, kinematics=config["kinematics"], integral=integral, observer=observer,
                attitude_limit_rad=config["attitude_limit_rad"],
                u0_floor_mps2=config["u0_floor_mps2"],
                fallback_kp_radps2=config["fallback_kp_radps2"],
                fallback_kd_radps=config["fallback_kd_radps"],
            )
        except ControllerConfigError:
            raise
        except (ValueError, TypeError) as exc:
            raise ControllerConfigError(f"invalid controller config: {exc}") from exc

    # --- the control law ----------------------------------------------------------------

    def _compute(self, state: VehicleState, reference: ReferenceSample) -> ControlOutput:
        # The law itself: never raises (the instance's compute() is this function when there is no
        # compensation, see __init__), so everything is inside one try.
        try:
            # ---- unpack (NED/FRD) and check finiteness of every input number
            t = state.time_s
            px, py, pz = state.position_ned_m
            vx, vy, vz = state.velocity_ned_mps
            phi, th, psi = state.euler_rad
            p, q, r = state.rates_frd_radps
            rx, ry, rz = reference.position_ned_m
            rvx, rvy, rvz = reference.velocity_ned_mps
            rax, ray, raz = reference.acceleration_ned_mps2
            rjx, rjy, rjz = reference.jerk_ned_mps3
            rsx, rsy, rsz = reference.snap_ned_mps4
            ryaw, ryawd, ryawdd = reference.yaw_rad, reference.yaw_rate_radps, reference.yaw_accel_radps2
            # One sum: NaN or +-inf anywhere makes it non-finite (so does overflow of ~1e308 values).
            if not _isfinite(
                t + px + py + pz + vx + vy + vz + phi + th + psi + p + q + r
                + rx + ry + rz + rvx + rvy + rvz + rax + ray + raz + rjx + rjy + rjz + rsx + rsy + rsz
                + ryaw + ryawd + ryawdd + reference.time_s
            ):
                return self._fallback(state, Limit.GUARD_NONFINITE)
            g, mass, jx, jy, jz, tmin, tmax, qmx, qmy, qmz, u0_floor, lim, printed = self._k
            # ---- to the model frame (z up): y, z, theta, psi, q, r change sign
            phi = (phi + _PI) % _TWO_PI - _PI
            th = (-th + _PI) % _TWO_PI - _PI
            if phi > lim or phi < -lim or th > lim or th < -lim:
                return self._fallback(state, Limit.GUARD_ATTITUDE)
            # ---- disturbance observer: posterior at t (observer.py); committed only with a finite command
            obs_on = self.observer is not None
            if obs_on:
                ost = self._ost
                inj = self._obs_inject
                if inj is not None:
                    dvx, dvy, dvz, d1x, d1y, d1z, dwx, dwy, dwz = inj
                    oy = od = od1 = None
                else:
                    oy, od, od1 = _observer_update(ost, self._obs_k, t, vx, vy, vz, p, q, r)
                    dvx, dvy, dvz, dwx, dwy, dwz = od
                    d1x, d1y, d1z = od1[0], od1[1], od1[2]
                pf, qf, rf = p, q, r
                # model frame: z up
                dzm = -dvz
                d1zm = -d1z
            # (without an observer its terms are skipped, not added as zeros: the plain law's cost)
            psi = -psi
            q = -q
            r = -r
            sp, cp = _sin(phi), _cos(phi)
            st, ct = _sin(th), _cos(th)
            ss, cs = _sin(psi), _cos(psi)
            # ---- Euler rates Phi' = M Lambda, and Mdot Lambda (= Mdot M^-1 Phi'); errors in the model frame
            (sec_t, tt, sec_p, tp, phid, thd, psid, md1, md2, md3,
             ex, ey, ez, exd, eyd, ezd, epsi, epsid) = _model_frame_terms(
                p, q, r, sp, cp, st, ct, printed,
                px, py, pz, vx, vy, vz, psi, rx, ry, rz, rvx, rvy, rvz, ryaw, ryawd,
            )
            # ---- integral action: update the integral states
            integ = self.integral
            if integ is not None:
                # Nothing persistent changes before the command is known to be finite (commit below).
                ist = self._ist
                tp_ = ist.t_prev
                if tp_ is None:
                    dt = 0.0
                else:
                    dt = t - tp_
                    if dt < 0.0:
                        dt = 0.0
                    elif dt > integ.max_dt_s:
                        dt = integ.max_dt_s
                bp = integ.engage_position_m
                by = integ.engage_yaw_rad
                engaged = (
                    not ist.freeze and -bp <= ex <= bp and -bp <= ey <= bp and -bp <= ez <= bp
                    and -by <= epsi <= by
                )
                xiz, xipsi, xix, xiy = ist.xi
                if dt > 0.0 and engaged:
                    ep = ist.e_prev
                    h = 0.5 * dt
                    xiz += h * (ep[0] + ez)
                    xipsi += h * (ep[1] + epsi)
                    xix += h * (ep[2] + ex)
                    xiy += h * (ep[3] + ey)
                else:
                    dt = 0.0
                cm = self._c_max
                ch = ist.c_held
                b0, b1, b2 = integ.z
                a0, a1 = self._kz
                # z loop: correction corr_z to the plain law (IntegralAction: band, hold, back-calculation)
                dz = (b1 - a0) * ez + (b2 - a1) * ezd
                linear = engaged
                if engaged:
                    corr_z = b0 * xiz + dz
                    if corr_z > cm[0] or corr_z < -cm[0]:
                        corr_z = cm[0] if corr_z > 0.0 else -cm[0]
                        xiz = (corr_z - dz) / b0
                        linear = False
                else:
                    corr_z = ch[0]
                    xiz = (corr_z - dz) / b0
                if linear:  # 3rd order in xi_z
                    u0 = -(b0 * xiz + b1 * ez + b2 * ezd) + g - raz
                    ezdd = u0 - g + raz
                    u0d = -(b0 * ez + b1 * ezd + b2 * ezdd) - rjz
                    ezddd = u0d + rjz
                    u0dd = -(b0 * ezd + b1 * ezdd + b2 * ezddd) - rsz
                else:  # the plain law plus the constant correction
                    u0 = -(a0 * ez + a1 * ezd + corr_z) + g - raz
                    ezdd = u0 - g + raz
                    u0d = -(a0 * ezd + a1 * ezdd) - rjz
                    ezddd = u0d + rjz
                    u0dd = -(a0 * ezdd + a1 * ezddd) - rsz
                c0, c1, c2 = integ.yaw
                k0, k1 = self._kpsi
                dpsi = (c1 - k0) * epsi + (c2 - k1) * epsid
                if engaged:
                    corr_psi = c0 * xipsi + dpsi
                    if corr_psi > cm[1] or corr_psi < -cm[1]:
                        corr_psi = cm[1] if corr_psi > 0.0 else -cm[1]
                        xipsi = (corr_psi - dpsi) / c0
                else:
                    corr_psi = ch[1]
                    xipsi = (corr_psi - dpsi) / c0
                u1 = -(k0 * epsi + k1 * epsid + corr_psi) - ryawdd
            else:
                dt = 0.0
                xiz = xipsi = xix = xiy = 0.0
                a0, a1 = self._kz
                if obs_on:
                    u0 = -(a0 * ez + a1 * ezd) + g - raz - dzm
                    ezdd = u0 - g + raz + dzm
                    u0d = -(a0 * ezd + a1 * ezdd) - rjz - d1zm
                    ezddd = u0d + rjz + d1zm
                else:
                    u0 = -(a0 * ez + a1 * ezd) + g - raz
                    ezdd = u0 - g + raz
                    u0d = -(a0 * ezd + a1 * ezdd) - rjz
                    ezddd = u0d + rjz
                u0dd = -(a0 * ezdd + a1 * ezddd) - rsz
                c0, c1 = self._kpsi
                u1 = -(c0 * epsi + c1 * epsid) - ryawdd
            if not u0 > u0_floor:  # also catches NaN
                return self._fallback(state, Limit.GUARD_U0 if _isfinite(u0) else Limit.GUARD_NONFINITE)
            # ---- translational terms in the heading frame (_ucfas_terms.heading_frame_terms)
            sec_t2, big_a, tps, d_u, d_w, xdd, ydd, xddd, yddd = _heading_frame_terms(
                sec_t, tt, sec_p, tp, phid, thd, psid, u0, u0d, u0dd, u1, cs, ss
            )
            if obs_on:
                xdd = xdd + dvx
                ydd = ydd - dvy
                xddd = xddd + d1x
                yddd = yddd - d1y
            exdd = xdd - rax
            eydd = ydd + ray
            exddd = xddd - rjx
            eyddd = yddd + rjy
            d0, d1, d2, d3 = self._kx
            e0, e1, e2, e3 = self._ky
            fx = d0 * ex + d1 * exd + d2 * exdd + d3 * exddd
            fy = e0 * ey + e1 * eyd + e2 * eydd + e3 * eyddd
            if integ is not None:  # corrections to the plain law, clipped to the band (back-calculated xi)
                f0, f1, f2, f3, f4 = integ.x
                dx = (f1 - d0) * ex + (f2 - d1) * exd + (f3 - d2) * exdd + (f4 - d3) * exddd
                m = cm[2]
                if engaged:
                    corr_x = f0 * xix + dx
                    if corr_x > m or corr_x < -m:
                        corr_x = m if corr_x > 0.0 else -m
                        xix = (corr_x - dx) / f0
                else:
                    corr_x = ch[2]
                    xix = (corr_x - dx) / f0
                f0, f1, f2, f3, f4 = integ.y
                dy = (f1 - e0) * ey + (f2 - e1) * eyd + (f3 - e2) * eydd + (f4 - e3) * eyddd
                m = cm[3]
                if engaged:
                    corr_y = f0 * xiy + dy
                    if corr_y > m or corr_y < -m:
                        corr_y = m if corr_y > 0.0 else -m
                        xiy = (corr_y - dy) / f0
                else:
                    corr_y = ch[3]
                    xiy = (corr_y - dy) / f0
                fx += corr_x
                fy += corr_y
            wx = rsx - fx
            wy = -rsy - fy
            # ---- u2 = G_X^-1 (w - g_X), then tau = J (M^-1 (ubar - Mdot Lambda) - Lring) and T
            u2a, u2b, det_gam, tau_x, tau_y, tau_z, thrust = _input_inversion(
                wx, wy, cs, ss, d_u, d_w, u0, u1, sec_t2, big_a, tps, tt, md1, md2, md3,
                sp, cp, st, ct, p, q, r, jx, jy, jz, mass, printed,
            )
            # ---- back to FRD and saturate
            if obs_on:
                tfx = tau_x - jx * dwx
                tfy = -tau_y - jy * dwy
                tfz = -tau_z - jz * dwz
            else:
                tfx = tau_x
                tfy = -tau_y
                tfz = -tau_z
            det_gx = u0 * u0 * det_gam
            if not _isfinite(
                thrust + tfx + tfy + tfz + u0d + u0dd + u1 + u2a + u2b + det_gx + xddd + yddd
                + xiz + xipsi + xix + xiy
            ):
                return self._fallback(state, Limit.GUARD_NONFINITE)
            limits = 0
            tc = thrust
            if tc > tmax:
                tc = tmax
                limits |= _T_HI
            elif tc < tmin:
                tc = tmin
                limits |= _T_LO
            cx, cy, cz = tfx, tfy, tfz
            qm = qmx
            if cx > qm:
                cx = qm
                limits |= _Q_X
            elif cx < -qm:
                cx = -qm
                limits |= _Q_X
            qm = qmy
            if cy > qm:
                cy = qm
                limits |= _Q_Y
            elif cy < -qm:
                cy = -qm
                limits |= _Q_Y
            qm = qmz
            if cz > qm:
                cz = qm
                limits |= _Q_Z
            elif cz < -qm:
                cz = -qm
                limits |= _Q_Z
            if obs_on and inj is None:  # commit the observer: posterior, the interval's model accelerations
                _observer_commit(ost, t, oy, od, od1, sp, cp, -st, ct, -ss, cs, pf, qf, rf, tc, cx, cy, cz,
                                 limits != 0, self._obs_m)
            if integ is not None:  # commit the integral state
                ist.t_prev = t
                ist.freeze = limits != 0
                ist.engaged = engaged
                ep = ist.e_prev
                ep[0] = ez
                ep[1] = epsi
                ep[2] = ex
                ep[3] = ey
                xi = ist.xi
                xi[0] = xiz
                xi[1] = xipsi
                xi[2] = xix
                xi[3] = xiy
                ch[0] = corr_z
                ch[1] = corr_psi
                ch[2] = corr_x
                ch[3] = corr_y
                engaged_i = 1 if engaged else 0
            else:
                engaged_i = 0
            if obs_on:
                dv3, d13, dw3 = (dvx, dvy, dvz), (d1x, d1y, d1z), (dwx, dwy, dwz)
            else:
                dv3 = d13 = dw3 = _ZERO3
            diag = UCFASDiagnostics(
                u0, u0d, u0dd, u1, (u2a, u2b), det_gx, thrust, (tfx, tfy, tfz),
                (xdd, ydd), (xddd, yddd), xiz, xipsi, (xix, xiy), dt, engaged_i, dv3, d13, dw3,
            )
            return control_output(tc, (cx, cy, cz), _SAT_FLAGS[limits], diag)
        except Exception:  # compute() must never raise: bounded fallback instead
            return self._fallback_safe(state, Limit.GUARD_NONFINITE)

    # --- known actuator lag and delay (compensation.py) --------------------------------

    def _compute_compensated(self, state: VehicleState, reference: ReferenceSample) -> ControlOutput:
        """Predict over the delay, run the law there, lead the lag; the observer sees the measurement."""
        self._obs_inject = None
        t = state.time_s
        act = self._act
        obs = self.observer is not None
        values = (t, *state.position_ned_m, *state.velocity_ned_mps, *state.euler_rad, *state.rates_frd_radps)
        if not _isfinite(sum(values)):
            return self._fallback(state, Limit.GUARD_NONFINITE)
        tp = self._t_prev_comp
        if tp is not None and 0.0 < t - tp <= 0.05:
            self._h_comp = t - tp
        elif tp is not None and not 0.0 <= t - tp <= MAX_ACTUATOR_GAP_S:
            act.reset()  # time went backwards or stood still too long: what was in flight is gone
            self._torque_prev = None
        self._t_prev_comp = t
        act.advance(t)
        inj = None
        if obs:
            vx, vy, vz = state.velocity_ned_mps
            p, q, r = state.rates_frd_radps
            oy, od, od1 = _observer_update(self._ost, self._obs_k, t, vx, vy, vz, p, q, r)
            inj = (od[0], od[1], od[2], od1[0], od1[1], od1[2], od[3], od[4], od[5])
        law_state, law_ref = state, reference
        if act.delay_s > 0.0:
            force = torque = (0.0, 0.0, 0.0)
            if inj is not None:
                m = self._m
                force = (m * inj[0], m * inj[1], m * inj[2])
                torque = (self._jx * inj[6], self._jy * inj[7], self._jz * inj[8])
            law_state = act.predict(self._body, state, force, torque)
            law_ref = shift_reference(reference, act.delay_s)
        self._obs_inject = inj
        try:
            out = self._compute(law_state, law_ref)
        finally:
            self._obs_inject = None
        c = out.command
        cmd = (c.thrust_n, *c.torque_frd_nm)
        limits = int(out.limits)
        diag = out.diagnostics
        tau_m = act.tau_s
        guarded = limits & ~_SAT_MASK
        if tau_m > 0.0 and not guarded:
            phi, th, _ = law_state.euler_rad
            p, q, r = law_state.rates_frd_radps
            sp, cp, tt = _sin(phi), _cos(phi), math.tan(th)
            phid = p + tt * (sp * q + cp * r)
            thd = cp * q - sp * r
            thrust = diag.thrust_unsat_n
            thrust += tau_m * thrust * (diag.u0_dot / diag.u0 + sp / cp * phid + tt * thd)
            tq = list(diag.torque_unsat_frd_nm)
            prev = self._torque_prev
            if prev is not None and 0.0 < t - prev[0] <= 0.05:
                k = tau_m / (t - prev[0])
                lead = [tq[i] + k * (tq[i] - prev[1][i]) for i in range(3)]
            else:
                lead = tq
            self._torque_prev = (t, diag.torque_unsat_frd_nm)
            limits = 0
            tc = thrust
            if tc > self._tmax:
                tc, limits = self._tmax, limits | _T_HI
            elif tc < self._tmin:
                tc, limits = self._tmin, limits | _T_LO
            clipped = []
            for i, (qm, flag) in enumerate(((self._qx, _Q_X), (self._qy, _Q_Y), (self._qz, _Q_Z))):
                v = lead[i]
                if v > qm:
                    v, limits = qm, limits | flag
                elif v < -qm:
                    v, limits = -qm, limits | flag
                clipped.append(v)
            cmd = (tc, clipped[0], clipped[1], clipped[2])
            if not _isfinite(sum(cmd)):
                return self._fallback(state, Limit.GUARD_NONFINITE)
            out = control_output(tc, (cmd[1], cmd[2], cmd[3]), _SAT_FLAGS[limits], diag)
        elif guarded:
            self._torque_prev = None
        act.push(t, cmd)
        if obs and guarded:
            self._observer_hold(t)
        elif obs:
            u = act.mean_applied(t, self._h_comp)
            phi, th, psi = state.euler_rad
            p, q, r = state.rates_frd_radps
            _observer_commit(self._ost, t, oy, od, od1, _sin(phi), _cos(phi), _sin(th), _cos(th), _sin(psi),
                             _cos(psi), p, q, r, u[0], u[1], u[2], u[3], limits != 0, self._obs_m)
        return out

    def _observer_hold(self, t: object) -> None:
        """A guard at time ``t``: hold the estimates (dropped once held past max_hold_s)."""
        ost = self._ost
        ost.frozen = True
        if isinstance(t, (int, float)) and _isfinite(t):
            ost.t_prev = float(t)
            if ost.hold_t0 is None:
                ost.hold_t0 = float(t)
            elif t - ost.hold_t0 > self.observer.max_hold_s:  # type: ignore[union-attr]
                ost.d = [0.0] * 6
                ost.d1 = [0.0] * 6

    # --- fallback ---------------------------------------------------------------------

    def _fallback_safe(self, state: object, flag: Limit) -> ControlOutput:
        try:
            return self._fallback(state, flag)
        except Exception:  # last resort: hover-weight thrust, zero torque
            t = min(max(self._m * self._g, self._tmin), self._tmax)
            diag = UCFASDiagnostics(0.0, 0.0, 0.0, 0.0, (0.0, 0.0), 0.0, t, (0.0, 0.0, 0.0))
            return ControlOutput(Command(t, (0.0, 0.0, 0.0)), Limit.GUARD_NONFINITE, diag)

    def _fallback(self, state: object, flag: Limit) -> ControlOutput:
        """Bounded fallback: hover-weight (or u0-floor) thrust and a levelling PD torque (see module doc)."""
        ist = self._ist
        if self.observer is not None and self._obs_inject is None:
            self._observer_hold(getattr(state, "time_s", None))
        if self.integral is not None:
            ist.freeze = True
            t = getattr(state, "time_s", None)
            if isinstance(t, (int, float)) and _isfinite(t):
                ist.t_prev = float(t)
        try:
            roll, pitch, _ = state.euler_rad  # type: ignore[attr-defined]
            roll, pitch = wrap_pi(float(roll)), wrap_pi(float(pitch))  # inf -> nan
        except Exception:
            roll = pitch = math.nan
        try:
            p, q, r = state.rates_frd_radps  # type: ignore[attr-defined]
            p, q, r = float(p), float(q), float(r)
        except Exception:
            p = q = r = math.nan
        kp, kd = self.fallback_kp_radps2, self.fallback_kd_radps
        tx = -self._jx * (kp * roll + kd * p)
        ty = -self._jy * (kp * pitch + kd * q)
        tz = -self._jz * (kd * r)
        tx = tx if _isfinite(tx) else 0.0
        ty = ty if _isfinite(ty) else 0.0
        tz = tz if _isfinite(tz) else 0.0
        limits = int(flag)
        qm = self._qx
        cx = qm if tx > qm else (-qm if tx < -qm else tx)
        if cx != tx:
            limits |= _Q_X
        qm = self._qy
        cy = qm if ty > qm else (-qm if ty < -qm else ty)
        if cy != ty:
            limits |= _Q_Y
        qm = self._qz
        cz = qm if tz > qm else (-qm if tz < -qm else tz)
        if cz != tz:
            limits |= _Q_Z
        thrust = self._m * self._g
        if flag == Limit.GUARD_U0:
            cc = math.cos(roll) * math.cos(pitch)
            if cc > 0.0:  # False for NaN
                thrust = self._m * self.u0_floor_mps2 / cc
        tc = thrust
        if tc > self._tmax:
            tc = self._tmax
            limits |= _T_HI
        elif tc < self._tmin:
            tc = self._tmin
            limits |= _T_LO
        xi = ist.xi
        od, od1 = self._ost.d, self._ost.d1  # held (zeros without an observer)
        diag = UCFASDiagnostics(
            0.0, 0.0, 0.0, 0.0, (0.0, 0.0), 0.0, thrust, (tx, ty, tz),
            integral_z_m_s=xi[0], integral_yaw_rad_s=xi[1], integral_xy_m_s=(xi[2], xi[3]),
            disturbance_accel_ned_mps2=(od[0], od[1], od[2]),
            disturbance_accel_rate_ned_mps3=(od1[0], od1[1], od1[2]),
            disturbance_angular_accel_frd_radps2=(od[3], od[4], od[5]),
        )
        return ControlOutput(Command(tc, (cx, cy, cz)), _ALL_FLAGS[limits], diag)
