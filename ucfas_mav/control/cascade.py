"""PX4-style cascade baseline: the bundled vehicle's own flight control behind ``types.Controller``.

The loops are :mod:`ucfas_mav.control.px4_cascade`'s ``PositionController`` (position P,
velocity PID, acceleration to thrust vector and attitude, PX4 ``PositionControl``),
``AttitudeController`` (quaternion-error P with reduced-attitude / yaw-weight
prioritisation, PX4 ``AttitudeControl``) and ``RateController`` (rate PID, PX4
``RateControl``, physical units: torque = J x angular acceleration). This module adapts
them: ``VehicleState`` (NED/FRD, Z-Y-X Euler) to their inputs, the reference to a
``PositionSetpoint`` with velocity, acceleration and yaw-rate feed-forward, their thrust
[N] and torque [N m] to a :class:`~ucfas_mav.core.types.Command` with limit flags.

Gains (method): linearised about hover, with rate I and D and velocity D at zero, a
horizontal axis closes to

    s^5 + K_r s^4 + K_a K_r s^3 + K_a K_r K_v s^2 + K_a K_r (K_v K_p + K_i) s + K_a K_r K_i K_p,

the vertical axis to s^3 + K_v s^2 + (K_v K_p + K_i) s + K_i K_p and yaw to
s^2 + K_r s + K_a K_r (K_p position P, K_v velocity P, K_i velocity I, K_a attitude P,
K_r rate P). Every coefficient is a product of loop gains, so a real pole set is placed
exactly by solving for them in turn (K_p from a quadratic): :func:`matched_gains` puts
each horizontal axis on UC-FAS's {-5, -6, -7, -8} plus the velocity-integrator pole
(-0.5 rad/s), z on UC-FAS's {-4, -5} plus the integrator pole, yaw on {-4, -5}. Rate I
and D (PX4 has them for torque offsets and airframe lag) stay 0: the simulated plant has
neither and the match is exact without them. The limits stay the vehicle's PX4-like
defaults (45 deg tilt, 5 m/s and 5 m/s^2 horizontal, 3 / 1.5 m/s up / down).

The attitude controller follows PX4's ``setProportionalGain``: it scales the yaw error by
the yaw weight and divides MC_YAW_P by it, so the yaw P given to it is the linearised yaw
gain K_a itself (a yaw weight <= 1e-4 leaves yaw uncontrolled: K_a = 0).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from ucfas_mav.control._common import clamp_command, hover_thrust_n, reference_is_finite
from ucfas_mav.control.px4_cascade import (
    AttitudeController,
    AttitudeGains,
    CascadeGains,
    PositionController,
    PositionGains,
    PositionSetpoint,
    RateController,
    RateGains,
)
from ucfas_mav.core.frames import euler_zyx_to_quat
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.types import ControlOutput, Limit, ReferenceSample, Vec3, VehicleState

__all__ = [
    "CascadeController",
    "CascadeDiagnostics",
    "CascadeGains",
    "characteristic_polynomials",
    "eigenvalues",
    "gains_from_poles",
    "matched_gains",
]

_ZERO: Vec3 = (0.0, 0.0, 0.0)
#: Velocity-integrator pole of :func:`matched_gains` [rad/s].
DEFAULT_INTEGRATOR_POLE = -0.5


def _split_position_integral(k_v: float, b: float, c: float, axis: str) -> tuple[float, float]:
    """Solve K_v K_p + K_i = b, K_i K_p = c for (K_p, K_i), taking the larger K_p."""
    if c == 0.0:
        return b / k_v, 0.0
    disc = b * b - 4.0 * k_v * c
    if disc < 0.0:
        raise ValueError(
            f"no real {axis} cascade realises these poles (the K_p quadratic has discriminant "
            f"{disc:.3g}); move the integrator pole closer to 0"
        )
    kp = (b + math.sqrt(disc)) / (2.0 * k_v)
    return kp, b - k_v * kp


def gains_from_poles(
    params: VehicleParams,
    *,
    xy: tuple[float, float, float, float] = (-5.0, -6.0, -7.0, -8.0),
    z: tuple[float, float] = (-4.0, -5.0),
    yaw: tuple[float, float] = (-4.0, -5.0),
    integrator_pole: float = DEFAULT_INTEGRATOR_POLE,
    base: CascadeGains | None = None,
) -> CascadeGains:
    """Cascade gains placing the linearised hover closed-loop poles exactly (module docstring).

    Args:
        params: the vehicle the controller assumes (thrust limits become the position
            controller's thrust range; the gains themselves are per unit mass / inertia).
        xy: four real negative poles per horizontal axis [rad/s].
        z: two real negative poles of the vertical axis [rad/s].
        yaw: two real negative poles of yaw [rad/s].
        integrator_pole: the extra pole of the velocity integrator on xy and z [rad/s],
            negative; 0 switches the velocity integrator off.
        base: limits and other settings to keep (default: the vehicle's defaults).

    Raises:
        ValueError: poles not real and negative, or no real cascade realises them.
    """
    for name, poles in (("xy", xy), ("z", z), ("yaw", yaw)):
        if any(not isinstance(p, (int, float)) or not math.isfinite(p) or p >= 0.0 for p in poles):
            raise ValueError(f"{name} poles must be real, finite and negative, got {poles}")
    if not math.isfinite(integrator_pole) or integrator_pole > 0.0:
        raise ValueError(f"integrator_pole must be <= 0, got {integrator_pole}")
    extra = [integrator_pole] if integrator_pole < 0.0 else []
    cxy = list(np.poly(list(xy) + extra)[1:]) + ([] if extra else [0.0])
    c4, c3, c2, c1, c0 = cxy
    k_r, k_a, k_v = c4, c3 / c4, c2 / c3
    kp_xy, ki_xy = _split_position_integral(k_v, c1 / c3, c0 / c3, "xy")
    cz = list(np.poly(list(z) + extra)[1:]) + ([] if extra else [0.0])
    kv_z, c1z, c0z = cz
    kp_z, ki_z = _split_position_integral(kv_z, c1z, c0z, "z")
    cy = np.poly(list(yaw))
    kr_yaw, ka_yaw = float(cy[1]), float(cy[2] / cy[1])

    base = base if base is not None else CascadeGains()
    position = replace(
        base.position,
        pos_p_xy=kp_xy,
        pos_p_z=kp_z,
        vel_p_xy=k_v,
        vel_p_z=kv_z,
        vel_i_xy=ki_xy,
        vel_i_z=ki_z,
        vel_d_xy=0.0,
        vel_d_z=0.0,
        thrust_min_frac=max(params.thrust_min_n, 0.0) / params.thrust_max_n,
        thrust_max_frac=1.0,
    )
    if not base.attitude.yaw_weight > 1e-4:
        raise ValueError("the attitude yaw weight must be > 0 for the yaw loop to be placed")
    attitude = replace(base.attitude, p=(k_a, k_a, ka_yaw))
    rate = replace(base.rate, p=(k_r, k_r, kr_yaw), i=_ZERO, d=_ZERO, ff=_ZERO, gyroscopic_compensation=False)
    return CascadeGains(position=position, attitude=attitude, rate=rate)


def matched_gains(params: VehicleParams) -> CascadeGains:
    """Gains matching UC-FAS's paper design poles (plus the velocity integrator at -0.5 rad/s)."""
    return gains_from_poles(params)


def characteristic_polynomials(gains: CascadeGains) -> dict[str, np.ndarray]:
    """Linearised hover closed-loop characteristic polynomials, highest power first.

    Keys ``north``, ``east`` (degree 5, 4 without velocity I), ``down`` (3 or 2), ``yaw`` (2).
    Valid when rate I, rate D and velocity D are zero (as :func:`gains_from_poles` sets them).
    """
    pg, ag, rg = gains.position, gains.attitude, gains.rate
    out: dict[str, np.ndarray] = {}
    for axis, body in (("north", 1), ("east", 0)):  # north <-> pitch, east <-> roll
        kp, kv, ki = pg.pos_p_xy, pg.vel_p_xy, pg.vel_i_xy
        kr, ka = rg.p[body], ag.p[body]
        coeffs = [1.0, kr, ka * kr, ka * kr * kv, ka * kr * (kv * kp + ki), ka * kr * ki * kp]
        out[axis] = np.trim_zeros(np.array(coeffs), "b")
    kp, kv, ki = pg.pos_p_z, pg.vel_p_z, pg.vel_i_z
    out["down"] = np.trim_zeros(np.array([1.0, kv, kv * kp + ki, ki * kp]), "b")
    ka_yaw = ag.p[2] if ag.yaw_weight > 1e-4 else 0.0  # the attitude controller compensates the weight
    out["yaw"] = np.array([1.0, rg.p[2], rg.p[2] * ka_yaw])
    return out


def eigenvalues(gains: CascadeGains) -> dict[str, np.ndarray]:
    """Roots of :func:`characteristic_polynomials`, sorted."""
    return {k: np.sort_complex(np.roots(v)) for k, v in characteristic_polynomials(gains).items()}


@dataclass(frozen=True, slots=True)
class CascadeDiagnostics:
    """Internals of one cascade step.

    Attributes:
        velocity_setpoint_ned_mps: v_sp [m/s] (NED).
        acceleration_setpoint_ned_mps2: a_sp [m/s^2] (NED).
        attitude_setpoint_quat: q_sp (w, x, y, z), FRD -> NED.
        rates_setpoint_frd_radps: body-rate setpoint [rad/s] (FRD).
        thrust_setpoint_n: the position controller's collective thrust [N].
        velocity_integral_ned_mps2: velocity integrator state [m/s^2] (NED).
        dt_s: the step the loops integrated over [s].
    """

    velocity_setpoint_ned_mps: Vec3
    acceleration_setpoint_ned_mps2: Vec3
    attitude_setpoint_quat: tuple[float, float, float, float]
    rates_setpoint_frd_radps: Vec3
    thrust_setpoint_n: float
    velocity_integral_ned_mps2: Vec3
    dt_s: float


class CascadeController:
    """PX4-style cascade baseline (implements ``types.Controller``).

    Args:
        params: vehicle parameters the controller assumes (mass, gravity, inertia, limits).
        gains: :class:`ucfas_mav.control.px4_cascade.CascadeGains`; default :func:`matched_gains`.
        control_period_s: step used when the state's time gives none (first call, a gap
            longer than ``max_dt_s``) [s].
        max_dt_s: longest state-time step integrated as is [s]; time going backwards
            resets the loops (a new run).

    Attributes:
        position, attitude, rate: the wrapped vehicle controllers.
    """

    name = "cascade"

    def __init__(
        self,
        params: VehicleParams,
        gains: CascadeGains | None = None,
        *,
        control_period_s: float = 0.004,
        max_dt_s: float = 0.1,
    ) -> None:
        if not (math.isfinite(control_period_s) and control_period_s > 0.0):
            raise ValueError(f"control_period_s must be > 0, got {control_period_s}")
        if not (math.isfinite(max_dt_s) and max_dt_s >= control_period_s):
            raise ValueError(f"max_dt_s must be >= control_period_s, got {max_dt_s}")
        self.params = params
        self.gains = gains if gains is not None else matched_gains(params)
        self.control_period_s = float(control_period_s)
        self.max_dt_s = float(max_dt_s)
        self.position = PositionController(
            params.mass_kg, params.gravity_mps2, params.thrust_max_n, self.gains.position
        )
        self.attitude = AttitudeController(self.gains.attitude)
        self.rate = RateController(params.inertia_kgm2, params.torque_max_nm, self.gains.rate)
        self._last_time_s: float | None = None

    def to_config(self) -> dict[str, object]:
        """JSON-safe configuration (params, the three gain sets, timing)."""
        return {
            "controller": self.name,
            "params": self.params.to_dict(),
            "gains": _jsonable(asdict(self.gains)),
            "control_period_s": self.control_period_s,
            "max_dt_s": self.max_dt_s,
        }

    @classmethod
    def from_config(cls, config: dict[str, object]) -> CascadeController:
        """Inverse of :meth:`to_config`."""
        g = dict(config["gains"])  # type: ignore[arg-type]
        gains = CascadeGains(
            position=PositionGains(**g["position"]),
            attitude=AttitudeGains(**_tuples(g["attitude"])),
            rate=RateGains(**_tuples(g["rate"])),
        )
        return cls(
            VehicleParams.from_dict(dict(config["params"])),  # type: ignore[arg-type]
            gains,
            control_period_s=float(config["control_period_s"]),  # type: ignore[arg-type]
            max_dt_s=float(config["max_dt_s"]),  # type: ignore[arg-type]
        )

    def reset(self) -> None:
        """Clear the integrators and the derivative memories."""
        self.position.reset()
        self.rate.reset()
        self._last_time_s = None

    def _fallback(self, state: VehicleState, guard: Limit) -> ControlOutput:
        """Bounded command when the inputs are unusable: hover thrust, rate damping."""
        p = self.params
        rates = state.rates_frd_radps
        torque = _ZERO
        if all(math.isfinite(w) for w in rates):
            kr, j = self.gains.rate.p, p.inertia_kgm2
            torque = (-j[0] * kr[0] * rates[0], -j[1] * kr[1] * rates[1], -j[2] * kr[2] * rates[2])
        command, limits = clamp_command(p, hover_thrust_n(p), torque)
        return ControlOutput(command, limits | guard, None)

    def compute(self, state: VehicleState, reference: ReferenceSample) -> ControlOutput:
        """Thrust [N] and FRD torque [N m] for one state (NED/FRD) and reference sample (NED)."""
        if not state.is_finite() or not reference_is_finite(reference):
            return self._fallback(state, Limit.GUARD_NONFINITE)
        dt = self.control_period_s
        if self._last_time_s is not None:
            step = state.time_s - self._last_time_s
            if step < 0.0:
                self.reset()
            elif 0.0 < step <= self.max_dt_s:
                dt = step
        self._last_time_s = state.time_s
        q = euler_zyx_to_quat(*state.euler_rad)
        setpoint = PositionSetpoint(
            position_ned_m=reference.position_ned_m,
            velocity_ned_mps=reference.velocity_ned_mps,
            acceleration_ned_mps2=reference.acceleration_ned_mps2,
            yaw_rad=reference.yaw_rad,
            yaw_rate_radps=reference.yaw_rate_radps,
        )
        att = self.position.compute(
            dt, state.position_ned_m, state.velocity_ned_mps, setpoint, yaw_now_rad=state.euler_rad[2]
        )
        rates_sp = self.attitude.compute(att.quat_frd_to_ned, q, att.yaw_rate_ff_radps)
        torque = self.rate.compute(rates_sp, state.rates_frd_radps, dt)
        thrust = att.thrust_n
        if not (math.isfinite(thrust) and all(math.isfinite(t) for t in torque)):
            return self._fallback(state, Limit.GUARD_NONFINITE)
        command, limits = clamp_command(self.params, thrust, torque)
        pg = self.gains.position
        if thrust >= pg.thrust_max_frac * self.params.thrust_max_n:
            limits |= Limit.THRUST_HIGH
        elif thrust <= pg.thrust_min_frac * self.params.thrust_max_n:
            limits |= Limit.THRUST_LOW
        for flag, sat in zip((Limit.TORQUE_X, Limit.TORQUE_Y, Limit.TORQUE_Z), self.rate.saturated):
            if sat:
                limits |= flag
        vi = self.position.vel_integral_mps2
        diag = CascadeDiagnostics(
            velocity_setpoint_ned_mps=att.velocity_sp_ned_mps,
            acceleration_setpoint_ned_mps2=att.acceleration_sp_ned_mps2,
            attitude_setpoint_quat=att.quat_frd_to_ned,
            rates_setpoint_frd_radps=rates_sp,
            thrust_setpoint_n=thrust,
            velocity_integral_ned_mps2=(vi[0], vi[1], vi[2]),
            dt_s=dt,
        )
        return ControlOutput(command, limits, diag)


def _jsonable(obj: object) -> object:
    if isinstance(obj, dict):
        return {k: _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    return obj


def _tuples(d: dict[str, object]) -> dict[str, object]:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}
