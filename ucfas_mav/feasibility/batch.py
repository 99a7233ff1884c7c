"""Batched simulation: N vehicles flying one reference under the same UC-FAS law, advanced together.

The plain law of :meth:`ucfas_mav.control.ucfas.UCFASController.compute` on arrays (no
integral action; both kinematics conventions, every guard and its fallback): its closed-form
terms are the controller's own functions (:mod:`ucfas_mav.control._ucfas_terms`) called on
numpy arrays, the guards and saturation are their array forms; with a numpy transcription
of the actuator chain of :func:`ucfas_mav.simulation.simulate` (clamp to the
vehicle's limits, first-order motor lag, thrust and torque scales, linear drag toward the
wind with the same seeded Gauss-Markov gusts), in the same operations in the same order; the
RK4 step is :class:`ucfas_mav.core.rigid_body.RigidBody`'s own
(:func:`~ucfas_mav.core.rigid_body.rk4_step` on arrays). So each vehicle follows the scalar
simulation to rounding (tests/test_feasibility_batch.py: 1e-12 per step). Each vehicle has
its own :class:`VehicleParams` (the controller's model and the actuator limits) and its own
:class:`Scenario` (plant mismatch, lag, wind, gusts, start).

Not batched (a clear error): command latency, sensor noise, the aerodynamic model, and
integral action; :func:`ucfas_mav.simulation.simulate` runs those one vehicle at a time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ucfas_mav.control._ucfas_terms import (
    heading_frame_terms,
    input_inversion,
    model_frame_terms,
)
from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.frames import euler_zyx_to_quat
from ucfas_mav.core.gains import UCFASGains
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.rigid_body import rk4_step
from ucfas_mav.core.types import Limit
from ucfas_mav.reference.trajectories import Trajectory
from ucfas_mav.simulation import Scenario, reference_attitude

__all__ = ["BatchResult", "BatchUCFAS", "simulate_batch"]

_PI = math.pi
_TWO_PI = 2.0 * math.pi
_T_LO = int(Limit.THRUST_LOW)
_T_HI = int(Limit.THRUST_HIGH)
_Q = (int(Limit.TORQUE_X), int(Limit.TORQUE_Y), int(Limit.TORQUE_Z))
_G_NF = int(Limit.GUARD_NONFINITE)
_G_ATT = int(Limit.GUARD_ATTITUDE)
_G_U0 = int(Limit.GUARD_U0)
_SAT = _T_LO | _T_HI | _Q[0] | _Q[1] | _Q[2]


def _col(values: Sequence[float]) -> np.ndarray:
    return np.asarray(values, dtype=float)


class BatchUCFAS:
    """The UC-FAS law for N vehicles at once (plain law; see the module docstring).

    Args:
        params: one :class:`VehicleParams` per vehicle (the controller's model and limits).
        gains: the gain rows (shared).
        kinematics, attitude_limit_rad, u0_floor_mps2, fallback_kp_radps2, fallback_kd_radps:
            as :class:`UCFASController` (shared).
    """

    def __init__(
        self,
        params: Sequence[VehicleParams],
        gains: UCFASGains = UCFASGains.paper(),  # noqa: B008
        *,
        kinematics: str = "zyx",
        attitude_limit_rad: float = math.radians(85.0),
        u0_floor_mps2: float | None = None,
        fallback_kp_radps2: float = 36.0,
        fallback_kd_radps: float = 12.0,
    ) -> None:
        # validation through the scalar controller (same errors, same defaults)
        ref = UCFASController(
            params[0],
            gains,
            kinematics=kinematics,
            attitude_limit_rad=attitude_limit_rad,
            u0_floor_mps2=u0_floor_mps2,
            fallback_kp_radps2=fallback_kp_radps2,
            fallback_kd_radps=fallback_kd_radps,
        )
        for p in params[1:]:
            if not isinstance(p, VehicleParams):
                raise ValueError(f"params must be VehicleParams, got {type(p).__name__}")
        self.n = len(params)
        self.gains = gains
        self.printed = kinematics == "as-printed"
        self.lim = ref.attitude_limit_rad
        self.kp, self.kd = ref.fallback_kp_radps2, ref.fallback_kd_radps
        self.g = _col([p.gravity_mps2 for p in params])
        self.m = _col([p.mass_kg for p in params])
        self.jx, self.jy, self.jz = (_col([p.inertia_kgm2[i] for p in params]) for i in range(3))
        self.tmin = _col([p.thrust_min_n for p in params])
        self.tmax = _col([p.thrust_max_n for p in params])
        self.qmx, self.qmy, self.qmz = (_col([p.torque_max_nm[i] for p in params]) for i in range(3))
        floor = u0_floor_mps2
        self.u0_floor = _col([0.05 * p.gravity_mps2 if floor is None else floor for p in params])

    def compute(
        self, euler_ned: tuple, pos: tuple, vel: tuple, rates: tuple, ref: object, t: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Thrust [N], FRD torques [N m] and Limit bits (N,) for the state arrays and one reference sample."""
        px, py, pz = pos
        vx, vy, vz = vel
        phi0, th0, psi0 = euler_ned
        p, q, r = rates
        rx, ry, rz = ref.position_ned_m
        rvx, rvy, rvz = ref.velocity_ned_mps
        rax, ray, raz = ref.acceleration_ned_mps2
        rjx, rjy, rjz = ref.jerk_ned_mps3
        rsx, rsy, rsz = ref.snap_ned_mps4
        ryaw, ryawd, ryawdd = ref.yaw_rad, ref.yaw_rate_radps, ref.yaw_accel_radps2
        rsum = (
            rx
            + ry
            + rz
            + rvx
            + rvy
            + rvz
            + rax
            + ray
            + raz
            + rjx
            + rjy
            + rjz
            + rsx
            + rsy
            + rsz
            + ryaw
            + ryawd
            + ryawdd
            + ref.time_s
        )
        # the scalar sum's order: t, state, then the reference terms one by one
        total = t + px + py + pz + vx + vy + vz + phi0 + th0 + psi0 + p + q + r
        for v in (
            rx,
            ry,
            rz,
            rvx,
            rvy,
            rvz,
            rax,
            ray,
            raz,
            rjx,
            rjy,
            rjz,
            rsx,
            rsy,
            rsz,
            ryaw,
            ryawd,
            ryawdd,
            ref.time_s,
        ):
            total = total + v
        del rsum
        guard = np.where(np.isfinite(total), 0, _G_NF)
        g, mass, jx, jy, jz = self.g, self.m, self.jx, self.jy, self.jz
        lim = self.lim
        phi = (phi0 + _PI) % _TWO_PI - _PI
        th = (-th0 + _PI) % _TWO_PI - _PI
        att = (phi > lim) | (phi < -lim) | (th > lim) | (th < -lim)
        guard = np.where((guard == 0) & att, _G_ATT, guard)
        psi = -psi0
        q = -q
        r = -r
        sp, cp = np.sin(phi), np.cos(phi)
        st, ct = np.sin(th), np.cos(th)
        ss, cs = np.sin(psi), np.cos(psi)
        printed = self.printed
        (sec_t, tt, sec_p, tp, phid, thd, psid, md1, md2, md3,
         ex, ey, ez, exd, eyd, ezd, epsi, epsid) = model_frame_terms(
            p, q, r, sp, cp, st, ct, printed,
            px, py, pz, vx, vy, vz, psi, rx, ry, rz, rvx, rvy, rvz, ryaw, ryawd,
        )
        a0, a1 = self.gains.z
        u0 = -(a0 * ez + a1 * ezd) + g - raz
        ezdd = u0 - g + raz
        u0d = -(a0 * ezd + a1 * ezdd) - rjz
        ezddd = u0d + rjz
        u0dd = -(a0 * ezdd + a1 * ezddd) - rsz
        c0, c1 = self.gains.yaw
        u1 = -(c0 * epsi + c1 * epsid) - ryawdd
        u0_bad = ~(u0 > self.u0_floor)
        guard = np.where((guard == 0) & u0_bad, np.where(np.isfinite(u0), _G_U0, _G_NF), guard)
        sec_t2, big_a, tps, d_u, d_w, xdd, ydd, xddd, yddd = heading_frame_terms(
            sec_t, tt, sec_p, tp, phid, thd, psid, u0, u0d, u0dd, u1, cs, ss
        )
        exdd = xdd - rax
        eydd = ydd + ray
        exddd = xddd - rjx
        eyddd = yddd + rjy
        d0, d1, d2, d3 = self.gains.x
        e0, e1, e2, e3 = self.gains.y
        fx = d0 * ex + d1 * exd + d2 * exdd + d3 * exddd
        fy = e0 * ey + e1 * eyd + e2 * eydd + e3 * eyddd
        wx = rsx - fx
        wy = -rsy - fy
        u2a, u2b, det_gam, tau_x, tau_y, tau_z, thrust = input_inversion(
            wx, wy, cs, ss, d_u, d_w, u0, u1, sec_t2, big_a, tps, tt, md1, md2, md3,
            sp, cp, st, ct, p, q, r, jx, jy, jz, mass, printed,
        )
        tfx = tau_x
        tfy = -tau_y
        tfz = -tau_z
        det_gx = u0 * u0 * det_gam
        fin = np.isfinite(
            thrust
            + tfx
            + tfy
            + tfz
            + u0d
            + u0dd
            + u1
            + u2a
            + u2b
            + det_gx
            + xddd
            + yddd
            + 0.0
            + 0.0
            + 0.0
            + 0.0
        )
        guard = np.where((guard == 0) & ~fin, _G_NF, guard)
        limits = np.zeros(self.n, dtype=np.int64)
        tc = np.minimum(np.maximum(thrust, self.tmin), self.tmax)
        limits |= np.where(thrust > self.tmax, _T_HI, np.where(thrust < self.tmin, _T_LO, 0))
        cx = np.minimum(np.maximum(tfx, -self.qmx), self.qmx)
        cy = np.minimum(np.maximum(tfy, -self.qmy), self.qmy)
        cz = np.minimum(np.maximum(tfz, -self.qmz), self.qmz)
        limits |= np.where((tfx > self.qmx) | (tfx < -self.qmx), _Q[0], 0)
        limits |= np.where((tfy > self.qmy) | (tfy < -self.qmy), _Q[1], 0)
        limits |= np.where((tfz > self.qmz) | (tfz < -self.qmz), _Q[2], 0)
        if guard.any():
            gi = guard != 0
            ft, fcx, fcy, fcz, flim = self._fallback(phi0, th0, rates, guard)
            tc = np.where(gi, ft, tc)
            cx = np.where(gi, fcx, cx)
            cy = np.where(gi, fcy, cy)
            cz = np.where(gi, fcz, cz)
            limits = np.where(gi, flim, limits)
        return tc, cx, cy, cz, limits

    def _fallback(self, roll0: np.ndarray, pitch0: np.ndarray, rates: tuple, guard: np.ndarray) -> tuple:
        roll = (roll0 + _PI) % _TWO_PI - _PI
        pitch = (pitch0 + _PI) % _TWO_PI - _PI
        p, q, r = rates
        kp, kd = self.kp, self.kd
        tx = -self.jx * (kp * roll + kd * p)
        ty = -self.jy * (kp * pitch + kd * q)
        tz = -self.jz * (kd * r)
        tx = np.where(np.isfinite(tx), tx, 0.0)
        ty = np.where(np.isfinite(ty), ty, 0.0)
        tz = np.where(np.isfinite(tz), tz, 0.0)
        limits = guard.copy()
        cx = np.minimum(np.maximum(tx, -self.qmx), self.qmx)
        cy = np.minimum(np.maximum(ty, -self.qmy), self.qmy)
        cz = np.minimum(np.maximum(tz, -self.qmz), self.qmz)
        limits |= np.where(cx != tx, _Q[0], 0)
        limits |= np.where(cy != ty, _Q[1], 0)
        limits |= np.where(cz != tz, _Q[2], 0)
        thrust = self.m * self.g
        cc = np.cos(roll) * np.cos(pitch)
        with np.errstate(divide="ignore", invalid="ignore"):
            floor_t = self.m * self.u0_floor / cc
        thrust = np.where((guard == _G_U0) & (cc > 0.0), floor_t, thrust)
        tc = np.minimum(np.maximum(thrust, self.tmin), self.tmax)
        limits |= np.where(thrust > self.tmax, _T_HI, np.where(thrust < self.tmin, _T_LO, 0))
        return tc, cx, cy, cz, limits


@dataclass(frozen=True)
class BatchResult:
    """Small per-vehicle metrics of a batched run (N vehicles), plus the time series if recorded.

    Attributes:
        position_rms_m, position_max_m: position error after ``settle_s``, RMS and max [m]
            (nan for a vehicle that diverged before then).
        final_error_m: position error at the last step flown [m].
        tilt_max_deg: largest tilt (angle of the thrust axis from vertical) [deg].
        saturated_fraction: share of steps whose command a limit clipped.
        guarded_fraction: share of steps that took a guard's fallback.
        diverged: the vehicle's run stopped early; divergence_time_s when (nan otherwise).
        steps: control steps per vehicle.
        states: (steps, N, 13) position, velocity, quaternion, rates per step if recorded, else None.
        commands: (steps, N, 4) the controller's thrust and torques if recorded, else None.
    """

    position_rms_m: np.ndarray
    position_max_m: np.ndarray
    final_error_m: np.ndarray
    tilt_max_deg: np.ndarray
    saturated_fraction: np.ndarray
    guarded_fraction: np.ndarray
    diverged: np.ndarray
    divergence_time_s: np.ndarray
    steps: int
    states: np.ndarray | None = None
    commands: np.ndarray | None = None


def _check_scenario(sc: Scenario) -> None:
    unsupported = []
    if sc.latency_steps:
        unsupported.append("latency_steps")
    if any(
        getattr(sc, n) > 0
        for n in (
            "position_noise_std_m",
            "velocity_noise_std_mps",
            "euler_noise_std_rad",
            "rates_noise_std_radps",
        )
    ):
        unsupported.append("sensor noise")
    aero = getattr(sc, "aero_coefficients", None)
    if aero is not None and not aero().is_ideal:
        unsupported.append("the aerodynamic model")
    if unsupported:
        raise ValueError(f"the batched simulation does not model {', '.join(unsupported)}: use simulate()")


def simulate_batch(
    trajectory: Trajectory,
    params: Sequence[VehicleParams],
    scenarios: Sequence[Scenario] | None = None,
    *,
    gains: UCFASGains = UCFASGains.paper(),  # noqa: B008 - immutable
    kinematics: str = "zyx",
    duration_s: float | None = None,
    rate_hz: float = 250.0,
    physics_substeps: int = 1,
    max_position_error_m: float = 50.0,
    settle_s: float = 10.0,
    record: bool = False,
) -> BatchResult:
    """Fly ``trajectory`` with N vehicles at once (vehicle i: ``params[i]``, ``scenarios[i]``).

    Same arguments and meaning as :func:`ucfas_mav.simulation.simulate` (one controller law
    for all, :class:`BatchUCFAS`); a vehicle whose state becomes non-finite or whose
    position error exceeds ``max_position_error_m`` stops there (``diverged``).
    """
    n = len(params)
    if n < 1:
        raise ValueError("at least one vehicle is needed")
    scs = list(scenarios) if scenarios is not None else [Scenario()] * n
    if len(scs) != n:
        raise ValueError(f"{n} vehicles but {len(scs)} scenarios")
    for sc in scs:
        _check_scenario(sc)
    duration = trajectory.duration_s if duration_s is None else float(duration_s)
    rate = float(rate_hz)
    if not (math.isfinite(duration) and duration > 0 and math.isfinite(rate) and rate > 0):
        raise ValueError(f"duration_s and rate_hz must be > 0, got {duration_s}, {rate_hz}")
    if isinstance(physics_substeps, bool) or not isinstance(physics_substeps, int) or physics_substeps < 1:
        raise ValueError(f"physics_substeps must be an integer >= 1, got {physics_substeps!r}")
    n_steps = round(duration * rate)
    if n_steps < 1:
        raise ValueError(f"duration_s = {duration} s is shorter than one control period")
    dt = 1.0 / rate
    h = dt / physics_substeps
    ctrl = BatchUCFAS(params, gains, kinematics=kinematics)
    g = ctrl.g
    # --- plant
    mass = _col([p.mass_kg * sc.mass_scale for p, sc in zip(params, scs)])
    inv_m = 1.0 / mass
    jx, jy, jz = (
        _col([p.inertia_kgm2[i] * sc.inertia_scale[i] for p, sc in zip(params, scs)]) for i in range(3)
    )
    body_k = (inv_m, g, jx, jy, jz, jz - jy, jx - jz, jy - jx)
    ref0 = trajectory.sample(0.0)
    init = np.empty((n, 13))
    for i, (p, sc) in enumerate(zip(params, scs)):
        if sc.start == "reference":
            euler0, rates0 = reference_attitude(ref0, p.gravity_mps2)
            vel0 = ref0.velocity_ned_mps
        else:
            euler0, rates0, vel0 = (0.0, 0.0, ref0.yaw_rad), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        e_p, e_v, e_e, e_w = (
            sc.initial_position_error_ned_m,
            sc.initial_velocity_error_ned_mps,
            sc.initial_euler_error_rad,
            sc.initial_rates_error_frd_radps,
        )
        init[i, 0:3] = [ref0.position_ned_m[k] + e_p[k] for k in range(3)]
        init[i, 3:6] = [vel0[k] + e_v[k] for k in range(3)]
        init[i, 6:10] = euler_zyx_to_quat(euler0[0] + e_e[0], euler0[1] + e_e[1], euler0[2] + e_e[2])
        init[i, 10:13] = [rates0[k] + e_w[k] for k in range(3)]
    x, y, z, u, v, w, qa, qb, qc, qd, pp, qq, rr = (init[:, k].copy() for k in range(13))
    # --- disturbances (the same seeded gust streams as simulate())
    drag = _col([sc.drag_nspm for sc in scs])
    wind = np.array([sc.wind_ned_mps for sc in scs], dtype=float)
    gust = np.zeros((n_steps, n, 3))
    for i, sc in enumerate(scs):
        if sc.gust_std_mps > 0:
            _, ss_gust = np.random.SeedSequence(sc.seed).spawn(2)
            a = math.exp(-dt / sc.gust_time_constant_s)
            white = np.random.default_rng(ss_gust).standard_normal((n_steps, 3)) * sc.gust_std_mps
            gst = np.empty_like(white)
            gst[0] = white[0]
            b = math.sqrt(1.0 - a * a)
            for k in range(1, n_steps):
                gst[k] = a * gst[k - 1] + b * white[k]
            gust[:, i, :] = gst
    tau_m = _col([sc.motor_time_constant_s for sc in scs])
    with np.errstate(divide="ignore", invalid="ignore"):
        lag_a = np.where(tau_m > 0, np.exp(-h / np.where(tau_m > 0, tau_m, 1.0)), 0.0)
        lag_mean = np.where(tau_m > 0, tau_m / h * (1.0 - lag_a), 0.0)
    k_thrust = _col([sc.thrust_scale for sc in scs])
    k_torque = _col([sc.torque_scale for sc in scs])
    lag = None
    max_err2 = max_position_error_m * max_position_error_m
    alive = np.ones(n, dtype=bool)
    div_t = np.full(n, np.nan)
    sum2 = np.zeros(n)
    cnt = np.zeros(n)
    emax = np.zeros(n)
    efinal = np.zeros(n)
    tilt_cos_min = np.ones(n)
    n_sat = np.zeros(n)
    n_guard = np.zeros(n)
    n_flown = np.zeros(n)
    rec_s = np.empty((n_steps, n, 13)) if record else None
    rec_c = np.empty((n_steps, n, 4)) if record else None
    with np.errstate(all="ignore"):
        for k in range(n_steps):
            t = k * dt
            roll = np.arctan2(2.0 * (qa * qb + qc * qd), 1.0 - 2.0 * (qb * qb + qc * qc))
            sv = 2.0 * (qa * qc - qd * qb)
            pitch = np.arcsin(np.maximum(-1.0, np.minimum(1.0, sv)))
            yaw = np.arctan2(2.0 * (qa * qd + qb * qc), 1.0 - 2.0 * (qc * qc + qd * qd))
            ref = trajectory.sample(t)
            rp = ref.position_ned_m
            ex, ey, ez = x - rp[0], y - rp[1], z - rp[2]
            err2 = ex * ex + ey * ey + ez * ez
            total = u + v + w + qa + qb + qc + qd + pp + qq + rr
            bad = alive & ~(np.isfinite(err2) & np.isfinite(total) & (err2 <= max_err2))
            if bad.any():
                div_t[bad] = t
                alive &= ~bad
            if record:
                rec_s[k] = np.stack([x, y, z, u, v, w, qa, qb, qc, qd, pp, qq, rr], axis=1)
            thrust, tx, ty, tz, limits = ctrl.compute(
                (roll, pitch, yaw), (x, y, z), (u, v, w), (pp, qq, rr), ref, t
            )
            if record:
                rec_c[k] = np.stack([thrust, tx, ty, tz], axis=1)
            # metrics of the live vehicles
            if t >= settle_s:
                sum2 += np.where(alive, err2, 0.0)
                cnt += alive
                emax = np.where(alive, np.maximum(emax, err2), emax)
            efinal = np.where(alive, err2, efinal)
            tilt_cos_min = np.where(
                alive, np.minimum(tilt_cos_min, 1.0 - 2.0 * (qb * qb + qc * qc)), tilt_cos_min
            )
            n_flown += alive
            n_sat += alive & ((limits & _SAT) != 0)
            n_guard += alive & ((limits & (_G_NF | _G_ATT | _G_U0)) != 0)
            # the vehicle's actuator limits (the controller's clamp already applied them: same limits)
            tp_ = ctrl.tmax
            thrust_c = np.where(thrust > tp_, tp_, np.where(thrust < ctrl.tmin, ctrl.tmin, thrust))
            cx = np.where(tx > ctrl.qmx, ctrl.qmx, np.where(tx < -ctrl.qmx, -ctrl.qmx, tx))
            cy = np.where(ty > ctrl.qmy, ctrl.qmy, np.where(ty < -ctrl.qmy, -ctrl.qmy, ty))
            cz = np.where(tz > ctrl.qmz, ctrl.qmz, np.where(tz < -ctrl.qmz, -ctrl.qmz, tz))
            applied = (thrust_c, cx, cy, cz)
            if lag is None:
                lag = [a.copy() for a in applied]
            gw = gust[k]
            all_alive = bool(alive.all())
            for _ in range(physics_substeps):
                uu = [applied[i] + (lag[i] - applied[i]) * lag_mean for i in range(4)]
                lag = [applied[i] + (lag[i] - applied[i]) * lag_a for i in range(4)]
                f_t = uu[0] * k_thrust
                t_x, t_y, t_z = uu[1] * k_torque, uu[2] * k_torque, uu[3] * k_torque
                fx = -drag * (u - wind[:, 0] - gw[:, 0])
                fy = -drag * (v - wind[:, 1] - gw[:, 1])
                fz = -drag * (w - wind[:, 2] - gw[:, 2])
                pos, vel, quat, rates = rk4_step(
                    (x, y, z), (u, v, w), (qa, qb, qc, qd), (pp, qq, rr), f_t, (t_x, t_y, t_z),
                    (fx, fy, fz), h, body_k, np.sqrt,
                )
                new = (*pos, *vel, *quat, *rates)
                if not all_alive:
                    old = (x, y, z, u, v, w, qa, qb, qc, qd, pp, qq, rr)
                    new = tuple(np.where(alive, a, b) for a, b in zip(new, old))
                x, y, z, u, v, w, qa, qb, qc, qd, pp, qq, rr = new
    with np.errstate(invalid="ignore", divide="ignore"):
        rms = np.where(cnt > 0, np.sqrt(sum2 / np.maximum(cnt, 1)), np.nan)
        flown = np.maximum(n_flown, 1)
        return BatchResult(
            position_rms_m=rms,
            position_max_m=np.where(cnt > 0, np.sqrt(emax), np.nan),
            final_error_m=np.sqrt(efinal),
            tilt_max_deg=np.degrees(np.arccos(np.clip(tilt_cos_min, -1.0, 1.0))),
            saturated_fraction=n_sat / flown,
            guarded_fraction=n_guard / flown,
            diverged=~alive,
            divergence_time_s=div_t,
            steps=n_steps,
            states=rec_s,
            commands=rec_c,
        )
