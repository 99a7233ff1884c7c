"""Disturbance observer for UC-FAS: extended-state observers on the translational and the
rotational acceleration, and how their estimate enters the UC-FAS law.

Model (NED world, FRD body; ``b3 = R e3`` the FRD z axis in NED, thrust along ``-b3``)::

    v'  = g e3 - (T/m) b3 + d_v            d_v: unknown acceleration [m/s^2, NED]
    w'  = J^-1 (tau - w x J w) + d_w        d_w: unknown angular acceleration [rad/s^2, FRD]

``d_v`` lumps every force the model lacks (wind and drag, a mass or thrust-scale error,
a payload) divided by the model mass; ``d_w`` every torque it lacks (inertia error,
centre-of-gravity offset, rotor asymmetry) through J^-1. Each of the six axes carries an
extended-state observer of the chain ``y' = a + d, d' = d1, d1' = 0`` (``y`` the measured
velocity or body rate, ``a`` the model's acceleration, known from the state and the command):
constant and ramp disturbances are estimated without steady error.

**Continuous form and pole design** (the paper's parametric lemma). With the innovation
``e = y - y_hat``::

    y_hat' = a + d_hat + k2 e,   d_hat' = d1_hat + k1 e,   d1_hat' = k0 e

the estimation errors ``(e, d - d_hat, d1 - d1_hat)`` obey, whatever the input ``a``,
``e''' + k2 e'' + k1 e' + k0 e = d''`` (an observable-canonical chain, dual of a UC-FAS
loop), so ``[k0, k1, k2]`` is the row that :func:`ucfas_mav.core.gains.gains_from_poles`
(the lemma ``A = -Z F^m V^-1`` with the companion ``F``) gives for the observer poles:
:func:`continuous_gains`.

**Discrete form** (what runs, at the control instants ``t_k``, step ``h = t_k - t_(k-1)``).
The command is held over ``[t_(k-1), t_k]``; the mean model acceleration over that interval
is ``a_bar = a + h/2 a' + h^2/6 a''`` with (thrust held, attitude moving)
``a' = -(T/m) R (w x e3)``, ``a'' = -(T/m) R (w x (w x e3) + w' x e3)`` and, for the
rotation, ``w'_bar = w' + h/2 w''``, ``w'' = -J^-1 (w' x J w + w x J w')``. Predict and
correct (a current estimator)::

    y-  = y_hat + h a_bar + h d_hat + h^2/2 d1_hat,  d- = d_hat + h d1_hat,  d1- = d1_hat
    r = y_k - y-;  y_hat = y- + l1 r,  d_hat = d- + l2 r,  d1_hat = d1- + l3 r

With ``A = [[1, h, h^2/2], [0, 1, h], [0, 0, 1]]``, ``C = [1, 0, 0]`` the error obeys
``e_(k+1) = (I - L C) A e_k``; its characteristic polynomial
``z^3 + (h^2 l3/2 + h l2 + l1 - 3) z^2 + (h^2 l3/2 - h l2 - 2 l1 + 3) z + (l1 - 1)``
(derived with sympy) matched to ``prod (z - exp(p_i h)) = z^3 + c2 z^2 + c1 z + c0`` gives
:func:`discrete_gains`::

    l1 = 1 + c0,   l2 = (3 - 3 c0 - c1 + c2) / (2 h),   l3 = (1 + c0 + c1 + c2) / h^2

so the discrete observer has exactly the poles ``exp(p_i h)`` of the continuous design.

**In the UC-FAS law** (model frame, z up: ``d_m = (d_N, -d_E, -d_D)``; body
``(d_p, -d_q, -d_r)``)::

    u0  = -A0 [zbar, zbar'] + g + z*'' - d_z                zbar'' = -A0 [zbar, zbar']
    u0' = -A0 [zbar', zbar''] + z*''' - d1_z               zbar''' = -A0 [zbar', zbar'']
    u0'' = -A0 [zbar'', zbar'''] + z*''''                   (d'' = 0 in the ramp model)
    x'' = u0 f_x + d_x,   x''' = u0' f_x + u0 Gamma_x Phi' + d1_x
    tau = J (M^-1 (ubar - Mdot Lambda) - d_w) + Lambda x J Lambda

so that with exact estimates the plant is again ``z'' = u0 - g``, ``X'''' = g_X + G_X u2``,
``Lambda' = J^-1 (tau - Lambda x J Lambda)``: the designed linear loops. With estimation
errors ``eps`` the loops are the designed ones driven by ``eps``
(``zbar'' + a1 zbar' + a0 zbar = eps_z``, the x chain by ``a2 eps_x + a3 eps1_x`` and
the u0-derivative errors, the attitude by ``M eps_w``), and ``eps`` obeys the observer's
own autonomous dynamics: the combined closed loop is block-triangular, its eigenvalues
the UC-FAS poles and the observer poles (tests/test_observer_closed_loop.py checks this on
a numerical Jacobian of the nonlinear continuous loop).

**Bounds** (no wind-up): each estimate is clipped to its band after every update (the
state never leaves it); when the previous command was saturated or a guard fallback, after
a gap longer than ``max_dt_s`` or when time goes backwards, the disturbance estimates are
held (frozen) and the velocity / rate estimates restart at the measurement; a hold longer
than ``max_hold_s`` drops the estimates to zero (the plain law), so an estimate that drives
the command into saturation cannot hold itself there.

:class:`ReferenceObserver` is the readable implementation of the discrete observer (numpy,
rotation matrices); :class:`ucfas_mav.control.ucfas.UCFASController` inlines the same
arithmetic in its fast path (tests/test_observer_reference.py checks they agree).
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ucfas_mav.core.frames import euler_zyx_to_quat
from ucfas_mav.core.gains import GainDesignError, gains_from_poles

__all__ = [
    "DisturbanceObserver",
    "ObserverEstimate",
    "ReferenceObserver",
    "continuous_gains",
    "discrete_gains",
]


def _poles(name: str, value: object) -> tuple[float, float, float]:
    try:
        out = tuple(complex(v) for v in value)  # type: ignore[attr-defined]
    except (TypeError, ValueError):
        raise GainDesignError(f"{name} must be 3 real negative poles, got {value!r}") from None
    if len(out) != 3 or any(p.imag != 0.0 or not math.isfinite(p.real) or p.real >= 0.0 for p in out):
        raise GainDesignError(f"{name} must be 3 real negative finite poles [1/s], got {value!r}")
    return tuple(float(p.real) for p in out)  # type: ignore[return-value]


def continuous_gains(poles: tuple[float, ...]) -> tuple[float, float, float]:
    """``(k0, k1, k2)`` of the continuous observer with error poles ``poles`` [1/s] (the lemma)."""
    row = gains_from_poles(list(poles)).row
    return float(row[0]), float(row[1]), float(row[2])


def discrete_gains(poles: tuple[float, ...], h: float) -> tuple[float, float, float]:
    """``(l1, l2, l3)`` placing the discrete error poles at ``exp(p_i h)`` (module doc) [-, 1/s, 1/s^2]."""
    try:  # real poles (what DisturbanceObserver holds): the same numbers as the complex path, 5x faster
        z1, z2, z3 = math.exp(poles[0] * h), math.exp(poles[1] * h), math.exp(poles[2] * h)
        c2 = -(z1 + z2 + z3)
        c1 = z1 * z2 + z1 * z3 + z2 * z3
        c0 = -(z1 * z2 * z3)
    except TypeError:  # a complex conjugate pair
        w1, w2, w3 = (cmath.exp(p * h) for p in poles)
        c2 = -(w1 + w2 + w3).real
        c1 = (w1 * w2 + w1 * w3 + w2 * w3).real
        c0 = -(w1 * w2 * w3).real
    return 1.0 + c0, (3.0 - 3.0 * c0 - c1 + c2) / (2.0 * h), (1.0 + c0 + c1 + c2) / (h * h)


@dataclass(frozen=True, slots=True)
class DisturbanceObserver:
    """Configuration of the UC-FAS disturbance observer (option of ``UCFASController``).

    Attributes:
        translation_poles: 3 real error poles of each translational axis' observer [1/s].
        rotation_poles: 3 real error poles of each body axis' observer [1/s].
        max_accel_mps2: band of the force estimate ``|d_v|`` per NED axis [m/s^2].
        max_jerk_mps3: band of its rate ``|d1_v|`` [m/s^3].
        max_angular_accel_radps2: band of the torque estimate ``|d_w|`` per FRD axis [rad/s^2].
        max_angular_jerk_radps3: band of its rate [rad/s^3].
        max_dt_s: longest step the observer integrates; after a longer gap it restarts
            (estimates held) [s].
        max_hold_s: longest time the estimates are held under saturation or a guard; past
            it they drop to 0 (the plain law) until the observer runs again [s]. Without it an
            estimate that saturates the command would hold itself.
    """

    translation_poles: tuple[float, float, float] = (-20.0, -22.0, -24.0)
    rotation_poles: tuple[float, float, float] = (-20.0, -22.0, -24.0)
    max_accel_mps2: float = 5.0
    max_jerk_mps3: float = 50.0
    max_angular_accel_radps2: float = 50.0
    max_angular_jerk_radps3: float = 1000.0
    max_dt_s: float = 0.05
    max_hold_s: float = 0.25

    def __post_init__(self) -> None:
        object.__setattr__(self, "translation_poles", _poles("translation_poles", self.translation_poles))
        object.__setattr__(self, "rotation_poles", _poles("rotation_poles", self.rotation_poles))
        for name in ("max_accel_mps2", "max_jerk_mps3", "max_angular_accel_radps2", "max_angular_jerk_radps3",
                     "max_dt_s", "max_hold_s"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v <= 0:
                raise GainDesignError(f"DisturbanceObserver.{name} must be positive and finite, got {v!r}")
            object.__setattr__(self, name, float(v))

    def to_dict(self) -> dict[str, Any]:
        """JSON-safe plain form."""
        return {
            "translation_poles": list(self.translation_poles), "rotation_poles": list(self.rotation_poles),
            "max_accel_mps2": self.max_accel_mps2, "max_jerk_mps3": self.max_jerk_mps3,
            "max_angular_accel_radps2": self.max_angular_accel_radps2,
            "max_angular_jerk_radps3": self.max_angular_jerk_radps3, "max_dt_s": self.max_dt_s,
            "max_hold_s": self.max_hold_s,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DisturbanceObserver:
        """Inverse of :meth:`to_dict` (unknown keys are an error; missing keys keep defaults)."""
        if not isinstance(data, dict):
            raise GainDesignError(f"observer must be a mapping, got {type(data).__name__}")
        unknown = set(data) - set(cls.__dataclass_fields__)
        if unknown:
            raise GainDesignError(f"unknown observer key(s): {', '.join(sorted(unknown))}")
        return cls(**data)


@dataclass(frozen=True, slots=True)
class ObserverEstimate:
    """One posterior estimate.

    Attributes:
        velocity_ned_mps, rates_frd_radps: filtered velocity [m/s, NED] and body rates [rad/s, FRD].
        accel_ned_mps2, accel_rate_ned_mps3: force disturbance ``d_v`` and its rate [m/s^2, m/s^3, NED].
        angular_accel_frd_radps2, angular_accel_rate_frd_radps3: torque disturbance ``d_w`` and
            its rate [rad/s^2, rad/s^3, FRD].
    """

    velocity_ned_mps: tuple[float, float, float]
    accel_ned_mps2: tuple[float, float, float]
    accel_rate_ned_mps3: tuple[float, float, float]
    rates_frd_radps: tuple[float, float, float]
    angular_accel_frd_radps2: tuple[float, float, float]
    angular_accel_rate_frd_radps3: tuple[float, float, float]


def _clip(v: np.ndarray, bound: float) -> np.ndarray:
    return np.minimum(np.maximum(v, -bound), bound)


@dataclass
class ReferenceObserver:
    """Readable discrete observer (module doc), numpy and rotation matrices.

    Call :meth:`update` with each control instant's measurement, then :meth:`commit` with
    the command applied from that instant on (after the controller's clipping) and whether
    it was saturated or a guard fallback.

    Attributes:
        config: the observer's poles and bands.
        mass_kg, gravity_mps2, inertia_kgm2: the controller's model [kg, m/s^2, kg m^2 (FRD)].
    """

    config: DisturbanceObserver
    mass_kg: float
    gravity_mps2: float
    inertia_kgm2: tuple[float, float, float]
    _t: float | None = None
    _frozen: bool = True
    _hold_t0: float | None = None
    _y: np.ndarray = field(default_factory=lambda: np.zeros(6))  # v NED, w FRD
    _d: np.ndarray = field(default_factory=lambda: np.zeros(6))
    _d1: np.ndarray = field(default_factory=lambda: np.zeros(6))
    _a: np.ndarray = field(default_factory=lambda: np.zeros((3, 6)))  # Taylor terms a, a', a'' per axis

    def update(self, time_s: float, velocity_ned_mps: Any, rates_frd_radps: Any) -> ObserverEstimate:
        """Correct with the (finite) measurement at ``time_s`` [s]; returns the posterior."""
        with np.errstate(all="ignore"):  # absurd inputs are caught below, not warned about
            return self._update(time_s, velocity_ned_mps, rates_frd_radps)

    def _update(self, time_s: float, velocity_ned_mps: Any, rates_frd_radps: Any) -> ObserverEstimate:
        y = np.array([*velocity_ned_mps, *rates_frd_radps], dtype=float)
        h = None if self._t is None else time_s - self._t
        if self._frozen or h is None or not (0.0 < h <= self.config.max_dt_s):
            self._y = y
            if self._hold_t0 is not None and time_s - self._hold_t0 > self.config.max_hold_s:
                self._d, self._d1 = np.zeros(6), np.zeros(6)
        else:
            a0, a1, a2 = self._a
            a_bar = a0 + h / 2.0 * a1 + h * h / 6.0 * a2
            y_pred = self._y + h * a_bar + h * self._d + h * h / 2.0 * self._d1
            d_pred = self._d + h * self._d1
            r = y - y_pred
            c = self.config
            gains = [discrete_gains(c.translation_poles, h)] * 3 + [discrete_gains(c.rotation_poles, h)] * 3
            l1, l2, l3 = (np.array(g) for g in zip(*gains))
            bands = np.array([c.max_accel_mps2] * 3 + [c.max_angular_accel_radps2] * 3)
            rate_bands = np.array([c.max_jerk_mps3] * 3 + [c.max_angular_jerk_radps3] * 3)
            y_new = y_pred + l1 * r
            d_new = np.minimum(np.maximum(d_pred + l2 * r, -bands), bands)
            d1_new = np.minimum(np.maximum(self._d1 + l3 * r, -rate_bands), rate_bands)
            if np.all(np.isfinite(y_new)) and np.all(np.isfinite(d_new)) and np.all(np.isfinite(d1_new)):
                self._y, self._d, self._d1 = y_new, d_new, d1_new
            else:  # an absurd step: keep the estimates, restart at the measurement
                self._y = y
        self._t = time_s
        return self.estimate()

    def estimate(self) -> ObserverEstimate:
        """The current posterior."""
        y, d, d1 = self._y.tolist(), self._d.tolist(), self._d1.tolist()
        return ObserverEstimate(
            tuple(y[:3]), tuple(d[:3]), tuple(d1[:3]), tuple(y[3:]), tuple(d[3:]), tuple(d1[3:])  # type: ignore[arg-type]
        )

    def freeze(self, time_s: float) -> None:
        """No usable measurement or command at ``time_s`` [s]: hold the estimates, restart next time."""
        self._frozen = True
        if math.isfinite(time_s):
            self._t = time_s
            if self._hold_t0 is None:
                self._hold_t0 = time_s

    def commit(self, euler_rad: Any, rates_frd_radps: Any, thrust_n: float, torque_frd_nm: Any,
               frozen: bool) -> None:
        """Model accelerations of the interval ahead: the command held, the attitude moving."""
        with np.errstate(all="ignore"):
            self._commit(euler_rad, rates_frd_radps, thrust_n, torque_frd_nm, frozen)

    def _commit(self, euler_rad: Any, rates_frd_radps: Any, thrust_n: float, torque_frd_nm: Any,
                frozen: bool) -> None:
        w, x, yq, z = euler_zyx_to_quat(*euler_rad)
        rot = np.array([
            [1 - 2 * (yq * yq + z * z), 2 * (x * yq - w * z), 2 * (x * z + w * yq)],
            [2 * (x * yq + w * z), 1 - 2 * (x * x + z * z), 2 * (yq * z - w * x)],
            [2 * (x * z - w * yq), 2 * (yq * z + w * x), 1 - 2 * (x * x + yq * yq)],
        ])
        jv = np.array(self.inertia_kgm2, dtype=float)
        om = np.array(rates_frd_radps, dtype=float)
        tau = np.array(torque_frd_nm, dtype=float)
        e3 = np.array([0.0, 0.0, 1.0])
        om_dot = (tau - np.cross(om, jv * om)) / jv
        om_dot_total = om_dot + self._d[3:]  # with the torque estimate: how the body actually turns
        om_ddot = -(np.cross(om_dot_total, jv * om) + np.cross(om, jv * om_dot_total)) / jv
        k = thrust_n / self.mass_kg
        a = self.gravity_mps2 * e3 - k * rot @ e3
        a1 = -k * rot @ np.cross(om, e3)
        a2 = -k * rot @ (np.cross(om, np.cross(om, e3)) + np.cross(om_dot_total, e3))
        self._a = np.array([np.concatenate([a, om_dot]), np.concatenate([a1, om_ddot]),
                            np.concatenate([a2, np.zeros(3)])])
        self._frozen = bool(frozen) or not bool(np.all(np.isfinite(self._a)))
        if not self._frozen:
            self._hold_t0 = None
        elif self._hold_t0 is None:
            self._hold_t0 = self._t
