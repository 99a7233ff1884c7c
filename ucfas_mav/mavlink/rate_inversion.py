"""Body-rate setpoints that make an autopilot's PID rate loop produce a commanded torque (I/O-free).

The bridge's controller commands a torque ``tau`` [N m, FRD] held over one control period
T. Current autopilots accept body rates (SET_ATTITUDE_TARGET) and run their own rate loop
on them; PX4 (``src/lib/rate_control/rate_control.cpp``, ``RateControl::update``, wired in
``src/modules/mc_rate_control/MulticopterRateControl.cpp``) runs, at its gyro rate 1/h
(IMU_GYRO_RATEMAX, h << T), per FRD axis::

    w_f  = LPF2(w)                                  gyro low-pass, IMU_GYRO_CUTOFF
    a_f  = LPF2((w_j - w_{j-1}) / h)                D-term low-pass, IMU_DGYRO_CUTOFF
    u_j  = kp (s - w_f) + I_j - kd a_f + ff s       normalized torque
    I_{j+1} = clamp(I_j + i_factor ki (s - w_f) h, +-INT_LIM)
    yaw only:  y_j = y_{j-1} + alpha (u_j - y_{j-1}),  alpha = h / (h + 1 / (2 pi MC_YAW_TQ_CUTOFF))
    tau_j = S u_j                                   S: torque of normalized 1 (the allocation scale)

with s the (held) rate setpoint. So the torque is not a function of the setpoint alone: it
depends on the filter and integrator states, and on the rate itself, which the torque
changes within the period (``J w' = tau - w x J w``).

Derivation. Over one period of n = T / h loop steps, with the states known at its start
and the rigid body's response included, every quantity above is *affine* in s (the
filters, the PID and Euler's equation are linear in s; the gyroscopic term is taken from
the rate at the start of the period; the integrator's i-factor and clamp are evaluated at
the previous setpoint). Propagating the pair (c, d) of ``c + d s`` through the n steps gives
the produced torques ``tau_j = A_j + B_j s`` exactly, and the setpoint whose *mean* torque
over the period is the command::

    s = (tau_cmd - mean(A)) / mean(B)

A matched mean torque is a matched angular impulse: the rate at the end of the period is
the one the commanded torque gives (``w_{k+1} = w_k + T J^-1 (tau - w x J w)``), which is
what the controller relies on. (Matching the end value of the yaw filter instead would lag
half a period; a least-squares fit would not conserve the impulse.)

Matching window. The setpoints this sends keep the loop's output on the command; with the
rate held they follow the loop's zero dynamics, which a period-by-period match can make
unstable (ArduCopter's yaw: the target and error filters in series, see
:mod:`ucfas_mav.mavlink.arducopter_rate_inversion`). :meth:`RateSetpointInverter.zero_dynamics_matrix`
is that one-period map, built numerically (a unit perturbation of each loop state, the
inversion applied, one period run); per axis the setpoint matches the mean torque over the
fewest periods H, held, whose map has spectral radius < 1 (H = 1 for PX4's defaults: the
next period alone). For H > 1 the torque lags the command by about (H - 1) / 2 periods.

Latency. A setpoint computed from the state measured at t acts from t + d (the link both
ways: ``delay_s``): the model runs the setpoints already sent over [t, t + d) first
(numerically, the body driven by the torques they produce), and the new setpoint acts over
[t + d, t + d + T]; the command is the torque for that window, as a thrust/torque setpoint
sent over the same link would be. Loop steps are counted on the vehicle's clock
(``time_s`` of each measurement), so a late or missing state does not shift the model.

The loop's internal states are not observed. After each period the model is re-run over
it with the setpoint actually sent and the rate trajectory it predicted, corrected by a
linear ramp to end at the rate measured at the start of the new period: the model's
filters and integrator follow the autopilot's as long as the sampled rates agree. The
integrator is frozen while the caller says the vehicle is landed (PX4 does not integrate
then) and the model is reset when the loop is (mode entry).

Thrust. PX4 applies its thrust curve (THR_MDL_FAC) itself, after allocation
(``src/lib/mixer_module/functions/FunctionMotors.hpp``: each motor's relative thrust r
becomes the signal x solving ``r = f x^2 + (1 - f) x``); ArduCopter likewise linearizes with
MOT_THST_EXPO. The collective thrust setpoint is therefore relative thrust, linear in
newtons: inverting the curve again in the bridge would distort it. The bridge uses
``thrust = T / (m g) * MPC_THR_HOVER``, exact when the curve parameter models the motors
and idle thrust is small (see :mod:`ucfas_mav.mavlink.setpoints`).

The allocation scale S is PX4's ``ControlAllocationPseudoInverse`` normalization of the
effectiveness built from CA_ROTOR{i}_PX/PY/KM/CT (``ActuatorEffectivenessRotors``): roll
torque of rotor i ``-CT_i py_i``, pitch ``CT_i px_i``, yaw ``CT_i KM_i``; roll and pitch
columns of the pseudo-inverse scaled by ``sqrt(max(|m_roll|^2, |m_pitch|^2) / (n / 2))``,
yaw by its largest entry; normalized torque 1 is ``1 / scale`` in the effectiveness' units.
The newtons per unit of relative thrust come from the hover thrust (``m g / (n hover)``,
each rotor weighted by its CT), not from CT's absolute value, which airframes rarely tune.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from ucfas_mav.core.types import Vec3

_FLT_EPSILON = 1.1920929e-07
#: (c, d): the affine quantity c + d s in the setpoint s.
_Pair = tuple[float, float]
_I_FACTOR_RADPS = math.radians(400.0)
#: PX4 defaults used for a rate-loop parameter the autopilot does not report.
PX4_DEFAULTS: dict[str, float] = {
    "MC_ROLLRATE_P": 0.15, "MC_PITCHRATE_P": 0.15, "MC_YAWRATE_P": 0.2,
    "MC_ROLLRATE_I": 0.2, "MC_PITCHRATE_I": 0.2, "MC_YAWRATE_I": 0.1,
    "MC_ROLLRATE_D": 0.003, "MC_PITCHRATE_D": 0.003, "MC_YAWRATE_D": 0.0,
    "MC_ROLLRATE_FF": 0.0, "MC_PITCHRATE_FF": 0.0, "MC_YAWRATE_FF": 0.0,
    "MC_ROLLRATE_K": 1.0, "MC_PITCHRATE_K": 1.0, "MC_YAWRATE_K": 1.0,
    "MC_RR_INT_LIM": 0.3, "MC_PR_INT_LIM": 0.3, "MC_YR_INT_LIM": 0.3,
    "MC_YAW_TQ_CUTOFF": 2.0, "IMU_GYRO_CUTOFF": 40.0, "IMU_DGYRO_CUTOFF": 20.0,
}
#: Parameters the bridge reads from PX4 for the rate loop (all optional: PX4 defaults).
PX4_RATE_PARAMS: tuple[str, ...] = tuple(PX4_DEFAULTS)
#: Allocation geometry, per rotor i.
PX4_ROTOR_FIELDS: tuple[str, ...] = ("PX", "PY", "KM", "CT")


def lpf2p_coefficients(sample_hz: float, cutoff_hz: float) -> tuple[float, float, float, float, float]:
    """(b0, b1, b2, a1, a2) of PX4's ``math::LowPassFilter2p``; (1, 0, 0, 0, 0) when disabled."""
    if not (sample_hz > 0.0 and 0.0 < cutoff_hz < sample_hz / 2.0):
        return (1.0, 0.0, 0.0, 0.0, 0.0)
    fc = max(cutoff_hz, sample_hz * 0.001)
    ohm = math.tan(math.pi * fc / sample_hz)
    k = 2.0 * math.cos(math.pi / 4.0) * ohm
    c = 1.0 + k + ohm * ohm
    b0 = ohm * ohm / c
    return (b0, 2.0 * b0, b0, 2.0 * (ohm * ohm - 1.0) / c, (1.0 - k + ohm * ohm) / c)


class _AxisLaw(NamedTuple):
    """An autopilot's rate PID on one axis in (c, d) arithmetic, run by
    :meth:`RateSetpointInverter._run_axis` (one run at a time per axis).

    ``start(st, s_guess)``: take the law's states from the axis state ``st``, and the setpoint
    its integrator's clamp is evaluated at. ``step(w, w_f, s_c, s_d, landed, first)``: one
    loop step from the raw and the filtered rate (``first``: the first step after a reset), the
    law's output u. ``store(st)``: write the states reached back into ``st``.
    """

    start: Callable[[Any, float], None]
    step: Callable[[_Pair, _Pair, float, float, bool, bool], _Pair]
    store: Callable[[Any], None]


def _lpf2p_rest(w: _Pair, a1: float, a2: float, *, by_reciprocal: bool = False) -> _Pair:
    """The delays of a ``LowPassFilter2p`` (denominator a1, a2) at rest on the sample w [(c, d)].

    ``w / (1 + a1 + a2)``, or w itself when the sum is within FLT_EPSILON of 0 (``reset``);
    ``by_reciprocal``: as the product ``w * (1 / (1 + a1 + a2))`` (the ArduCopter model's form,
    which can differ from the quotient in the last bit).
    """
    den = 1.0 + a1 + a2
    if by_reciprocal:
        k = 1.0 / den if abs(den) > _FLT_EPSILON else 1.0
        return (w[0] * k, w[1] * k)
    if abs(den) > _FLT_EPSILON:
        return (w[0] / den, w[1] / den)
    return w


def _check_rate_loop_values(values: tuple[float, ...], loop_rate_hz: float, torque_per_unit_nm: Vec3,
                           kp: Vec3, ff: Vec3) -> None:
    """The checks every modelled rate loop's parameters pass.

    Args:
        values: every parameter, each finite and >= 0.
        loop_rate_hz, torque_per_unit_nm: the loop rate [Hz] and the torque scale [N m], > 0.
        kp, ff: P and FF gains per axis; P + FF > 0 on each.

    Raises:
        ValueError: the first check that fails.
    """
    if not all(math.isfinite(v) and v >= 0.0 for v in values):
        raise ValueError(f"rate-loop parameters must be finite and >= 0, got {values}")
    if not (loop_rate_hz > 0.0 and min(torque_per_unit_nm) > 0.0):
        raise ValueError("rate-loop rate and torque scale must be > 0")
    if min(k + f for k, f in zip(kp, ff, strict=True)) <= 0.0:
        raise ValueError("each axis needs P or FF > 0: the setpoint would not reach the torque")


def allocation_torque_per_unit(rotors: list[tuple[float, float, float, float]], newton_per_ct: float) -> Vec3:
    """Torque [N m] of normalized roll, pitch, yaw 1 for rotors (px [m], py [m], km [m], ct [-])."""
    n = len(rotors)
    e = np.zeros((6, n))
    for i, (px, py, km, ct) in enumerate(rotors):
        f = ct * newton_per_ct
        e[0, i], e[1, i], e[2, i], e[5, i] = -f * py, f * px, f * km, -f
    mix = np.linalg.pinv(e)
    s_rp = math.sqrt(max(float(mix[:, 0] @ mix[:, 0]), float(mix[:, 1] @ mix[:, 1])) / (n / 2.0))
    s_y = float(mix[:, 2].max())
    if not (s_rp > _FLT_EPSILON and s_y > _FLT_EPSILON):
        raise ValueError("the rotor geometry gives no roll/pitch/yaw authority")
    return (1.0 / s_rp, 1.0 / s_rp, 1.0 / s_y)


@dataclass(frozen=True, slots=True)
class RateLoopModel:
    """An autopilot's rate loop as the bridge models it (per FRD axis; PX4 names in brackets).

    Attributes:
        kp: K * P [1/(rad/s)]; ki: K * I [1/rad]; kd: K * D [s/rad]; ff: FF [1/(rad/s)]
            (MC_*RATE_P/I/D/FF/K), each giving normalized torque.
        int_lim: integrator limits [-] (MC_RR/PR/YR_INT_LIM).
        gyro_cutoff_hz: IMU_GYRO_CUTOFF; dgyro_cutoff_hz: IMU_DGYRO_CUTOFF;
        yaw_tq_cutoff_hz: MC_YAW_TQ_CUTOFF [Hz] (0 = off).
        loop_rate_hz: the rate loop's rate [Hz] (IMU_GYRO_RATEMAX).
        torque_per_unit_nm: torque of normalized 1 per axis [N m] (the allocation scale).
    """

    kp: Vec3
    ki: Vec3
    kd: Vec3
    ff: Vec3
    int_lim: Vec3
    gyro_cutoff_hz: float
    dgyro_cutoff_hz: float
    yaw_tq_cutoff_hz: float
    loop_rate_hz: float
    torque_per_unit_nm: Vec3

    def __post_init__(self) -> None:
        vals = (*self.kp, *self.ki, *self.kd, *self.ff, *self.int_lim, self.gyro_cutoff_hz,
                self.dgyro_cutoff_hz, self.yaw_tq_cutoff_hz, self.loop_rate_hz, *self.torque_per_unit_nm)
        _check_rate_loop_values(vals, self.loop_rate_hz, self.torque_per_unit_nm, self.kp, self.ff)

    @classmethod
    def from_px4_params(cls, params: Mapping[str, float], *, loop_rate_hz: float, weight_n: float,
                        hover_thrust: float, rotor_count: int = 4) -> RateLoopModel:
        """From PX4 parameters (missing rate-loop names: PX4 defaults; CA_ROTOR{i}_PX/PY/KM required).

        Raises:
            ValueError: missing rotor geometry or unusable values.
        """
        def get(name: str) -> float:
            v = params.get(name, PX4_DEFAULTS.get(name))
            if v is None or not math.isfinite(v):
                raise ValueError(f"parameter {name} missing or not finite")
            return float(v)

        axes = (("ROLLRATE", "RR"), ("PITCHRATE", "PR"), ("YAWRATE", "YR"))
        k = tuple(get(f"MC_{a}_K") for a, _ in axes)
        rotors = []
        for i in range(rotor_count):
            names = [f"CA_ROTOR{i}_{f}" for f in PX4_ROTOR_FIELDS]
            missing = [n for n in names[:3] if n not in params]
            if missing:
                raise ValueError(f"rotor geometry parameter(s) {', '.join(missing)} not reported")
            ct = params.get(names[3], 1.0)
            rotors.append((params[names[0]], params[names[1]], params[names[2]], ct))
        ct_mean = sum(r[3] for r in rotors) / rotor_count
        if not (ct_mean > 0.0 and 0.0 < hover_thrust < 1.0 and weight_n > 0.0):
            raise ValueError("CA_ROTOR*_CT, hover thrust and weight must be positive")
        rotors = [(px, py, km, ct / ct_mean) for px, py, km, ct in rotors]
        scale = allocation_torque_per_unit(rotors, weight_n / (rotor_count * hover_thrust))
        return cls(
            kp=tuple(k[j] * get(f"MC_{a}_P") for j, (a, _) in enumerate(axes)),  # type: ignore[arg-type]
            ki=tuple(k[j] * get(f"MC_{a}_I") for j, (a, _) in enumerate(axes)),  # type: ignore[arg-type]
            kd=tuple(k[j] * get(f"MC_{a}_D") for j, (a, _) in enumerate(axes)),  # type: ignore[arg-type]
            ff=tuple(get(f"MC_{a}_FF") for a, _ in axes),  # type: ignore[arg-type]
            int_lim=tuple(get(f"MC_{b}_INT_LIM") for _, b in axes),  # type: ignore[arg-type]
            gyro_cutoff_hz=get("IMU_GYRO_CUTOFF"),
            dgyro_cutoff_hz=get("IMU_DGYRO_CUTOFF"),
            yaw_tq_cutoff_hz=get("MC_YAW_TQ_CUTOFF"),
            loop_rate_hz=float(loop_rate_hz),
            torque_per_unit_nm=scale,
        )


class _AxisState:
    """One axis of the modelled loop: filter delays, previous raw rate, integrator, yaw filter."""

    __slots__ = ("a_d1", "a_d2", "fresh", "g_d1", "g_d2", "integ", "prev", "y")

    def __init__(self) -> None:
        self.g_d1 = self.g_d2 = self.a_d1 = self.a_d2 = self.prev = self.integ = self.y = 0.0
        self.fresh = True

    def vector(self) -> list[float]:
        return [self.g_d1, self.g_d2, self.a_d1, self.a_d2, self.prev, self.integ, self.y]

    def set_vector(self, v: list[float]) -> None:
        self.g_d1, self.g_d2, self.a_d1, self.a_d2, self.prev, self.integ, self.y = v
        self.fresh = False

    def copy(self) -> _AxisState:
        c = _AxisState()
        c.g_d1, c.g_d2, c.a_d1, c.a_d2 = self.g_d1, self.g_d2, self.a_d1, self.a_d2
        c.prev, c.integ, c.y, c.fresh = self.prev, self.integ, self.y, self.fresh
        return c


class RateSetpointInverter:
    """Rate setpoints [rad/s] whose mean torque through the modelled rate loop is the command.

    Args:
        model: the autopilot's rate loop.
        inertia_kgm2: principal inertia (Jx, Jy, Jz) about FRD [kg m^2].
        rate_max_radps: bound on each setpoint [rad/s].
    """

    def __init__(self, model: RateLoopModel, inertia_kgm2: Vec3, rate_max_radps: Vec3) -> None:
        self.model = model
        self.inertia_kgm2 = inertia_kgm2
        self.rate_max_radps = rate_max_radps
        fs = model.loop_rate_hz
        self._h = 1.0 / fs
        self._g = lpf2p_coefficients(fs, model.gyro_cutoff_hz)
        self._laws = [self._axis_law(ax) for ax in range(3)]
        self.reset()

    #: Longest matching window tried [periods].
    MAX_HORIZON_PERIODS = 8
    #: The gyro filter's start as ``w * (1 / den)`` (see :func:`_lpf2p_rest`).
    _GYRO_REST_BY_RECIPROCAL = False

    def _new_axis(self) -> _AxisState:
        return _AxisState()

    def reset(self) -> None:
        """Forget the loop's state (the autopilot's loop was reset: mode entry, arming)."""
        self._axes = [self._new_axis() for _ in range(3)]
        #: Loop step (time * loop rate) the modelled states are at; None before the first call.
        self._t_step: int | None = None
        #: Predicted rates from ``_t_step`` on, one per loop step.
        self._traj: list[Vec3] = []
        #: Setpoints sent: (first loop step it acts on, setpoint), in order.
        self._sent: list[tuple[int, Vec3]] = []
        self._landed_at_t = False
        self._last_sp: Vec3 = (0.0, 0.0, 0.0)
        if not hasattr(self, "_horizons"):
            self._horizons: dict[int, tuple[int, int, int]] = {}

    def zero_dynamics_matrix(self, ax: int, n: int, horizon: int) -> np.ndarray:
        """The one-period map of one axis' loop states under the inversion, the rate held at 0.

        With the measured rate pinned and a zero torque commanded, the setpoints the inversion
        sends are those that keep the loop's output at zero: the loop's zero dynamics. The map
        is linear (integrator clamps not reached), so each column is the response to a unit
        state; its spectral radius below 1 means the setpoints the inversion sends stay bounded.
        """
        base = self._new_axis()
        base.set_vector([0.0] * len(base.vector()))
        dim = len(base.vector())
        nh = n * horizon
        cols = []
        for i in range(dim):
            st = self._new_axis()
            v = [0.0] * dim
            v[i] = 1e-3
            st.set_vector(v)
            tq, _ = self._run_axis(ax, st.copy(), 0.0, [0.0] * (nh + 1), 0.0, 1.0, 0.0, 0.0, nh, False, False)
            b = sum(t[1] for t in tq) / nh
            s = -(sum(t[0] for t in tq) / nh) / b if abs(b) > 1e-15 else 0.0
            self._run_axis(ax, st, 0.0, [0.0] * (n + 1), 0.0, 0.0, 0.0, 0.0, n, False, True, [s] * n)
            cols.append([x / 1e-3 for x in st.vector()])
        m = np.array(cols).T
        # A state this axis never touches (PX4's yaw filter on roll and pitch) is no dynamics of it.
        eye = np.eye(dim)
        used = [i for i in range(dim)
                if not (np.array_equal(m[:, i], eye[i]) and np.array_equal(m[i], eye[i]))]
        return m[np.ix_(used, used)]

    def horizon_periods(self, n: int) -> tuple[int, int, int]:
        """Per axis, the fewest periods (n loop steps each) over which the held setpoint's mean
        torque is matched with bounded setpoints (spectral radius of
        :meth:`zero_dynamics_matrix` < 1); 1 (the next period alone) where that is stable."""
        got = self._horizons.get(n)
        if got is None:
            out = []
            for ax in range(3):
                best, best_rho = self.MAX_HORIZON_PERIODS, math.inf
                for h in range(1, self.MAX_HORIZON_PERIODS + 1):
                    rho = float(max(abs(np.linalg.eigvals(self.zero_dynamics_matrix(ax, n, h)))))
                    if rho < 1.0 - 1e-6:
                        best = h
                        break
                    if rho < best_rho:
                        best, best_rho = h, rho
                out.append(best)
            got = self._horizons[n] = (out[0], out[1], out[2])
        return got

    def _setpoint_at(self, step: int) -> Vec3:
        """The setpoint acting at a loop step (zero rates before the first one arrives: what the
        vehicle holds on the ground before the flight starts)."""
        cur: Vec3 = (0.0, 0.0, 0.0)
        for first, sp in self._sent:
            if first > step:
                break
            cur = sp
        return cur

    # One period of one axis, in affine arithmetic on (c, d) = c + d s.
    def _run_axis(self, ax: int, st: _AxisState, w0: float, w_in: list[float] | None, s_c: float,
                  s_d: float, s_guess: float, gyro_accel: float, n: int, landed: bool | list[bool],
                  exact: bool, s_steps: list[float] | None = None) -> tuple[list[_Pair], list[_Pair]]:
        """Torques [N m] and the rate trajectory (n + 1 samples), each as (c, d).

        Each loop step: the setpoint and the rate sample, the gyro low-pass (at rest on the
        first sample after a reset), the autopilot's PID law (:meth:`_axis_law`), the torque of
        its output, and the next rate: the rigid body's response or the next sample.
        ``w_in``: the rate samples to feed (exact re-run); None: integrate the rigid body.
        ``landed``: for the whole period, or per loop step. ``s_steps``: a numeric setpoint per
        step (replaces ``s_c``, ``s_d``). ``s_guess``: the setpoint the integrator's clamp and
        i-factor are evaluated at. ``exact``: write the states reached back into ``st`` (else
        ``st`` is only read).
        """
        gb0, gb1, gb2, ga1, ga2 = self._g
        sc = self.model.torque_per_unit_nm[ax]
        h = self._h
        inv_j = 1.0 / self.inertia_kgm2[ax]
        start, law, store = self._laws[ax]
        start(st, s_guess)
        steps_landed = landed if isinstance(landed, list) else [landed] * n
        g1c, g2c, g1d, g2d = st.g_d1, st.g_d2, 0.0, 0.0
        fresh = st.fresh
        w = (w0, 0.0)
        torques: list[_Pair] = []
        rates: list[_Pair] = [w]
        for j in range(n):
            if s_steps is not None:
                s_c, s_d = s_steps[j], 0.0
            if w_in is not None:
                w = (w_in[j], 0.0)
            if fresh:
                g1c, g1d = g2c, g2d = _lpf2p_rest(w, ga1, ga2, by_reciprocal=self._GYRO_REST_BY_RECIPROCAL)
            wc, wd = w
            d0c, d0d = wc - g1c * ga1 - g2c * ga2, wd - g1d * ga1 - g2d * ga2
            wf = (gb0 * d0c + gb1 * g1c + gb2 * g2c, gb0 * d0d + gb1 * g1d + gb2 * g2d)
            g2c, g2d, g1c, g1d = g1c, g1d, d0c, d0d
            u = law(w, wf, s_c, s_d, steps_landed[j], fresh)
            fresh = False
            tq = (sc * u[0], sc * u[1])
            torques.append(tq)
            if w_in is None:
                w = (wc + h * (tq[0] * inv_j - gyro_accel), wd + h * tq[1] * inv_j)
            else:
                w = (w_in[j + 1], 0.0)
            rates.append(w)
        if exact:
            st.g_d1, st.g_d2, st.fresh = g1c, g2c, fresh
            store(st)
        return torques, rates

    def _axis_law(self, ax: int) -> _AxisLaw:
        """PX4's rate PID on one axis: the D-term low-pass of the raw rate's difference (at rest
        on the first step), ``u = kp (s - w_f) + I - kd a_f + ff s``, the integrator (i-factor,
        clamp; held while landed), the yaw output filter."""
        m = self.model
        ab0, ab1, ab2, aa1, aa2 = lpf2p_coefficients(m.loop_rate_hz, m.dgyro_cutoff_hz)
        kp, ki, kd, ff, lim = m.kp[ax], m.ki[ax], m.kd[ax], m.ff[ax], m.int_lim[ax]
        h = self._h
        fs = m.loop_rate_hz
        yaw = ax == 2
        yc = m.yaw_tq_cutoff_hz
        al = h / (h + 1.0 / (2.0 * math.pi * yc)) if yc > _FLT_EPSILON else 1.0
        # State pairs (constant part, s coefficient), taken from the axis state by start().
        a1 = a2 = prev = integ = y = (0.0, 0.0)
        s_guess = 0.0

        def start(st: _AxisState, guess: float) -> None:
            nonlocal a1, a2, prev, integ, y, s_guess
            a1, a2, prev = (st.a_d1, 0.0), (st.a_d2, 0.0), (st.prev, 0.0)
            integ, y = (st.integ, 0.0), (st.y, 0.0)
            s_guess = guess

        def step(w: _Pair, wf: _Pair, s_c: float, s_d: float, landed: bool, first: bool) -> _Pair:
            nonlocal a1, a2, prev, integ, y
            if first:
                a1 = a2 = (0.0, 0.0)  # the D-term filter starts at rest (PX4 reset(0))
                raw_acc = (0.0, 0.0)
            else:
                raw_acc = ((w[0] - prev[0]) * fs, (w[1] - prev[1]) * fs)
            prev = w
            e0 = (raw_acc[0] - a1[0] * aa1 - a2[0] * aa2, raw_acc[1] - a1[1] * aa1 - a2[1] * aa2)
            af = (ab0 * e0[0] + ab1 * a1[0] + ab2 * a2[0], ab0 * e0[1] + ab1 * a1[1] + ab2 * a2[1])
            a2, a1 = a1, e0
            err = (s_c - wf[0], s_d - wf[1])
            u = (kp * err[0] + integ[0] - kd * af[0] + ff * s_c,
                 kp * err[1] + integ[1] - kd * af[1] + ff * s_d)
            if not landed and ki > 0.0:
                e_now = err[0] + err[1] * s_guess
                f = e_now / _I_FACTOR_RADPS
                f = max(0.0, 1.0 - f * f)
                nxt = (integ[0] + f * ki * err[0] * h, integ[1] + f * ki * err[1] * h)
                v = nxt[0] + nxt[1] * s_guess
                if v > lim:
                    nxt = (lim, 0.0)
                elif v < -lim:
                    nxt = (-lim, 0.0)
                integ = nxt
            if yaw:
                y = (y[0] + al * (u[0] - y[0]), y[1] + al * (u[1] - y[1]))
                u = y
            return u

        def store(st: _AxisState) -> None:
            st.a_d1, st.a_d2, st.prev, st.integ, st.y = a1[0], a2[0], prev[0], integ[0], y[0]

        return _AxisLaw(start, step, store)

    def rates(self, rates_frd_radps: Vec3, torque_frd_nm: Vec3, period_s: float,
              landed: bool = False, time_s: float | None = None, delay_s: float = 0.0) -> Vec3:
        """The setpoint [rad/s, FRD] for the next period, given the rates measured now [rad/s].

        Args:
            rates_frd_radps: measured body rates [rad/s] at ``time_s``.
            torque_frd_nm: the torque to produce over the period the setpoint acts [N m].
            period_s: control period [s] (the setpoint is held that long).
            landed: the vehicle rests on the ground (its loop does not integrate).
            time_s: the vehicle time of the measurement [s] (None: one period after the last call).
            delay_s: from the measurement to the setpoint's arrival at the rate loop [s].
        """
        fs = self.model.loop_rate_hz
        n = max(1, round(period_s * fs))
        if time_s is not None and math.isfinite(time_s):
            k_now = round(time_s * fs)
        else:
            k_now = self._t_step + n if self._t_step is not None else 0
        if self._t_step is not None and not self._t_step <= k_now <= self._t_step + round(fs):
            self.reset()  # time went back or jumped by over a second: the model knows nothing now
        self._commit(k_now, rates_frd_radps, landed)
        p, q, r = rates_frd_radps
        jx, jy, jz = self.inertia_kgm2
        gyro = ((jz - jy) * q * r / jx, (jx - jz) * p * r / jy, (jy - jx) * p * q / jz)
        d_steps = max(0, round(delay_s * fs)) if math.isfinite(delay_s) else 0
        a = k_now + d_steps
        sp = []
        traj_axes = []
        horizons = self.horizon_periods(n)
        known = [self._setpoint_at(k_now + j) for j in range(d_steps)]
        for ax in range(3):
            # The runs below only read the states, but the one over the delay moves them on.
            st = self._axes[ax]
            w = rates_frd_radps[ax]
            traj = [w]
            if d_steps:
                st = st.copy()
                _, w_pre = self._run_axis(ax, st, w, None, 0.0, 0.0, 0.0, gyro[ax], d_steps, landed, True,
                                          [v[ax] for v in known])
                w = w_pre[-1][0]
                traj += [c for c, _ in w_pre[1:]]
            nh = n * horizons[ax]
            tq, _ = self._run_axis(ax, st, w, None, 0.0, 1.0, self._last_sp[ax], gyro[ax], nh, landed, False)
            a_mean = sum(t[0] for t in tq) / nh
            b_mean = sum(t[1] for t in tq) / nh
            lim = self.rate_max_radps[ax]
            s = (torque_frd_nm[ax] - a_mean) / b_mean if b_mean > 1e-12 else w
            if not math.isfinite(s):
                s = w
            s = -lim if s < -lim else (lim if s > lim else s)
            sp.append(s)
            _, w_traj = self._run_axis(ax, st, w, None, s, 0.0, s, gyro[ax], n, landed, False)
            traj += [c for c, _ in w_traj[1:]]
            traj_axes.append(traj)
        out: Vec3 = (sp[0], sp[1], sp[2])
        self._traj = list(zip(*traj_axes, strict=True))  # type: ignore[arg-type]
        self._sent.append((a, out))
        self._last_sp = out
        return out

    def _commit(self, k_now: int, rates_frd_radps: Vec3, landed: bool) -> None:
        """Advance the modelled states to loop step ``k_now`` with the setpoints that acted.

        The rate trajectory fed is the one predicted, plus a ramp that ends on the measurement.
        """
        t0 = self._t_step
        if t0 is not None and k_now > t0:
            m = k_now - t0
            traj = self._traj[: m + 1] if self._traj else [rates_frd_radps]
            traj += [traj[-1]] * (m + 1 - len(traj))
            # The vehicle's loop runs before each physics step: on the ground at the start of a
            # stretch that ends airborne, only its first step saw "landed".
            was = self._landed_at_t
            steps_landed = [was] + [was and landed] * (m - 1)
            sps = [self._setpoint_at(t0 + j) for j in range(m)]
            for ax in range(3):
                delta = rates_frd_radps[ax] - traj[m][ax]
                corrected = [traj[j][ax] + delta * j / m for j in range(m + 1)]
                self._run_axis(ax, self._axes[ax], corrected[0], corrected, 0.0, 0.0, 0.0, 0.0, m,
                               steps_landed, True, [v[ax] for v in sps])
        self._t_step = k_now
        self._landed_at_t = landed
        # Setpoints no longer needed: all but the last one acting at or before now.
        keep = 0
        for i, (first, _) in enumerate(self._sent):
            if first <= k_now:
                keep = i
        del self._sent[:keep]
