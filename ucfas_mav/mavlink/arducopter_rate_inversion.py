"""Body-rate setpoints that make ArduCopter's rate loop produce a commanded torque (I/O-free).

ArduCopter's rate loop (``libraries/AC_AttitudeControl/AC_AttitudeControl_Multi.cpp``,
``rate_controller_run_dt``) runs at its loop rate 1/h (SCHED_LOOP_RATE, or the gyro rate
with FSTRATE_ENABLE) and feeds, per FRD axis, ``AC_PID::update_all(target, gyro, dt,
limit)`` plus ``get_ff()`` into the mixer (``_motors.set_roll(...)``,
``_motors.set_roll_ff(...)``). ``AC_PID::update_all`` (``libraries/AC_PID/AC_PID.cpp``)::

    w_f = LPF2(w)                                   INS_GYRO_FILTER (AP_InertialSensor)
    first sample after a reset:  T = s,  E = s - w_f,  D = 0
    otherwise:  T += aT (s - T)                      ATC_RAT_*_FLTT (target filter)
                E_last = E;  E += aE ((T - w_f) - E)  ATC_RAT_*_FLTE (error filter)
                D += aD ((E - E_last) / h - D)        ATC_RAT_*_FLTD (derivative filter)
    I = clamp(I + ki E h, +-IMAX)    (only shrinks while the mixer reports the axis limited)
    u = Dmod (kp E + kd D) + I + kff T               SMAX slew limiter: Dmod = 1 when SMAX = 0

with ``a = h / (h + 1 / (2 pi f_c))`` (``calc_lowpass_alpha_dt``; 1 for f_c = 0) and s the
held rate setpoint. ArduCopter's defaults (``AC_AttitudeControl_Multi.h``): roll/pitch P
0.135, I 0.135, D 0.0036, IMAX 0.5, FLTT 20, FLTE 0, FLTD 20; yaw P 0.18, I 0.018, D 0,
IMAX 0.5, FLTT 20, FLTE 2.5, FLTD 0; FF 0 and SMAX 0 on every axis.

Torque of a unit output. ``AP_MotorsMatrix::output_armed_stabilizing`` scales the roll,
pitch and yaw inputs (``(in + in_ff) * get_compensation_gain()``) and adds them, times each
motor's factor, to the throttle: ``thrust_i = throttle + r_i roll + p_i pitch + y_i yaw``,
the factors normalized so the largest roll/pitch factor and the largest yaw factor are 0.5
(``normalise_rpy_factors``). ``thrust_to_actuator`` then applies MOT_THST_EXPO, the
battery-voltage lift_max and the MOT_SPIN_MIN..MOT_SPIN_MAX range
(``AP_MotorsMulticopter::apply_thrust_curve_and_volt_scaling``); the compensation gain
``1 / lift_max`` (and the air-density ratio) cancel the voltage's and density's effect on
thrust, so a unit of ``thrust_i`` is a fixed force F, the thrust range between MOT_SPIN_MIN
and MOT_SPIN_MAX at full battery. ArduPilot has no parameter that gives F or the arm
lengths: the bridge takes F from the hover throttle (``m g = n F MOT_THST_HOVER``, exact
when the idle thrust at MOT_SPIN_MIN is small) and the geometry from the vehicle's
description (the bundled vehicle publishes it; a real vehicle's TOML gives
``arm_length_m`` and ``yaw_moment_ratio_m``). For the Quad-X frame (FRAME_CLASS 1,
FRAME_TYPE 1; ``AP_MotorsMatrix::setup_quad_matrix``: motors at +-45 and +-135 deg, yaw
factors +-1) every roll/pitch factor is +-0.5 and every yaw factor +-0.5, so unit inputs
give the torques::

    roll = pitch = 4 * 0.5 * a * F = 2 a F,   a = arm_length / sqrt(2)
    yaw  = 4 * 0.5 * kappa * F = 2 kappa F,    kappa = k_m / k_f  [m]

Inversion. As for PX4 (:mod:`ucfas_mav.mavlink.rate_inversion`, whose period loop,
latency handling and state re-synchronisation this class reuses): over one period every
quantity above is affine in s (the filters, the PID and Euler's equation are linear in s;
the integrator clamp is evaluated at the previous setpoint; the mixer is taken as
unsaturated, so ``limit`` is false), so the produced torques are ``A_j + B_j s`` exactly
and the setpoint is ``s = (tau_cmd - mean(A)) / mean(B)``. ArduCopter holds the integrators
at zero while landed (``set_throttle_out`` / the spool logic reset them), which the model
follows when the caller says landed.

Not modelled: GUIDED's input shaping and attitude P ahead of the rate loop
(``AC_AttitudeControl::input_rate_bf_roll_pitch_yaw``: the shaped rate target plus
ATC_ANG_*_P times the error to the integrated attitude target), the notch filters, mixer
saturation and the SMAX slew limiter's reduction (SMAX > 0).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from ucfas_mav.core.types import Vec3
from ucfas_mav.mavlink.rate_inversion import (
    RateSetpointInverter,
    _AxisLaw,
    _check_rate_loop_values,
    _Pair,
)

#: ArduCopter's rate-PID defaults (``AC_AttitudeControl_Multi.h``), per ATC_RAT_<axis>_<suffix>.
ARDUCOPTER_DEFAULTS: dict[str, float] = {
    **{f"ATC_RAT_{ax}_{k}": v for ax in ("RLL", "PIT") for k, v in (
        ("P", 0.135), ("I", 0.135), ("D", 0.0036), ("FF", 0.0), ("IMAX", 0.5), ("FLTT", 20.0),
        ("FLTE", 0.0), ("FLTD", 20.0), ("SMAX", 0.0))},
    **{f"ATC_RAT_YAW_{k}": v for k, v in (
        ("P", 0.18), ("I", 0.018), ("D", 0.0), ("FF", 0.0), ("IMAX", 0.5), ("FLTT", 20.0),
        ("FLTE", 2.5), ("FLTD", 0.0), ("SMAX", 0.0))},
    "INS_GYRO_FILTER": 20.0,
}
#: Parameters the bridge reads from ArduCopter for the rate loop (missing ones: the defaults).
ARDUCOPTER_RATE_PARAMS: tuple[str, ...] = tuple(ARDUCOPTER_DEFAULTS)
_AXES = ("RLL", "PIT", "YAW")


def lowpass_alpha(dt_s: float, cutoff_hz: float) -> float:
    """ArduPilot ``calc_lowpass_alpha_dt``: dt / (dt + 1 / (2 pi f_c)); 1 (no filter) for f_c <= 0."""
    if not (dt_s > 0.0 and cutoff_hz > 0.0):
        return 1.0
    return dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff_hz))


def quad_x_torque_per_unit(arm_length_m: float, yaw_moment_ratio_m: float, thrust_range_n: float) -> Vec3:
    """Torque [N m, FRD] of a unit ArduCopter roll, pitch, yaw input on a Quad-X frame.

    Args:
        arm_length_m: centre of mass to each rotor axis [m].
        yaw_moment_ratio_m: rotor yaw moment per newton of its thrust, k_m / k_f [m].
        thrust_range_n: one rotor's thrust for a unit motor thrust output [N].
    """
    if not all(math.isfinite(v) and v > 0.0 for v in (arm_length_m, yaw_moment_ratio_m, thrust_range_n)):
        raise ValueError("arm length, yaw moment ratio and rotor thrust range must be finite and > 0")
    a = arm_length_m / math.sqrt(2.0)
    return (2.0 * a * thrust_range_n, 2.0 * a * thrust_range_n, 2.0 * yaw_moment_ratio_m * thrust_range_n)


@dataclass(frozen=True, slots=True)
class ArduCopterLoopModel:
    """ArduCopter's rate loop as the bridge models it (per FRD axis; ArduPilot names in brackets).

    Attributes:
        kp [1/(rad/s)], ki [1/rad], kd [s/rad], ff [1/(rad/s)]: ATC_RAT_*_P/I/D/FF, each giving
            a normalized motor input.
        imax: integrator limits [-] (ATC_RAT_*_IMAX).
        filt_t_hz, filt_e_hz, filt_d_hz: target, error, derivative low-pass cutoffs [Hz]
            (ATC_RAT_*_FLTT/FLTE/FLTD; 0 = off).
        gyro_cutoff_hz: INS_GYRO_FILTER [Hz].
        loop_rate_hz: the rate loop's rate [Hz].
        torque_per_unit_nm: torque of a unit roll, pitch, yaw input [N m].
    """

    kp: Vec3
    ki: Vec3
    kd: Vec3
    ff: Vec3
    imax: Vec3
    filt_t_hz: Vec3
    filt_e_hz: Vec3
    filt_d_hz: Vec3
    gyro_cutoff_hz: float
    loop_rate_hz: float
    torque_per_unit_nm: Vec3

    def __post_init__(self) -> None:
        vals = (*self.kp, *self.ki, *self.kd, *self.ff, *self.imax, *self.filt_t_hz, *self.filt_e_hz,
                *self.filt_d_hz, self.gyro_cutoff_hz, self.loop_rate_hz, *self.torque_per_unit_nm)
        _check_rate_loop_values(vals, self.loop_rate_hz, self.torque_per_unit_nm, self.kp, self.ff)

    @classmethod
    def from_params(cls, params: Mapping[str, float], *, loop_rate_hz: float,
                    torque_per_unit_nm: Vec3) -> ArduCopterLoopModel:
        """From ArduPilot parameter names (missing names: ArduCopter's defaults).

        Raises:
            ValueError: unusable values, or SMAX > 0 (its slew limiter is not modelled).
        """
        def get(name: str) -> float:
            v = params.get(name, ARDUCOPTER_DEFAULTS[name])
            if not math.isfinite(v):
                raise ValueError(f"parameter {name} is not finite")
            return float(v)

        def axes(suffix: str) -> Vec3:
            return (get(f"ATC_RAT_RLL_{suffix}"), get(f"ATC_RAT_PIT_{suffix}"), get(f"ATC_RAT_YAW_{suffix}"))

        smax = [ax for ax in _AXES if get(f"ATC_RAT_{ax}_SMAX") > 0.0]
        if smax:
            raise ValueError(f"ATC_RAT_{smax[0]}_SMAX > 0: the slew limiter is not modelled (set it to 0)")
        return cls(kp=axes("P"), ki=axes("I"), kd=axes("D"), ff=axes("FF"),
                   imax=tuple(abs(v) for v in axes("IMAX")),  # type: ignore[arg-type]
                   filt_t_hz=axes("FLTT"), filt_e_hz=axes("FLTE"), filt_d_hz=axes("FLTD"),
                   gyro_cutoff_hz=get("INS_GYRO_FILTER"), loop_rate_hz=float(loop_rate_hz),
                   torque_per_unit_nm=torque_per_unit_nm)


class _AcAxisState:
    """One axis of the modelled loop: gyro filter delays, PID target/error/derivative, integrator."""

    __slots__ = ("deriv", "error", "fresh", "g_d1", "g_d2", "integ", "target")

    def __init__(self) -> None:
        self.g_d1 = self.g_d2 = self.target = self.error = self.deriv = self.integ = 0.0
        self.fresh = True

    def vector(self) -> list[float]:
        return [self.g_d1, self.g_d2, self.target, self.error, self.deriv, self.integ]

    def set_vector(self, v: list[float]) -> None:
        self.g_d1, self.g_d2, self.target, self.error, self.deriv, self.integ = v
        self.fresh = False

    def copy(self) -> _AcAxisState:
        c = _AcAxisState()
        c.g_d1, c.g_d2, c.target, c.error = self.g_d1, self.g_d2, self.target, self.error
        c.deriv, c.integ, c.fresh = self.deriv, self.integ, self.fresh
        return c


class ArduCopterSetpointInverter(RateSetpointInverter):
    """Rate setpoints [rad/s] whose mean torque through ArduCopter's modelled rate loop is the command.

    Args:
        model: ArduCopter's rate loop.
        inertia_kgm2: principal inertia (Jx, Jy, Jz) about FRD [kg m^2].
        rate_max_radps: bound on each setpoint [rad/s].
    """

    def __init__(self, model: ArduCopterLoopModel, inertia_kgm2: Vec3,  # type: ignore[override]
                 rate_max_radps: Vec3) -> None:
        super().__init__(model, inertia_kgm2, rate_max_radps)  # type: ignore[arg-type]

    _GYRO_REST_BY_RECIPROCAL = True

    def _new_axis(self) -> _AcAxisState:  # type: ignore[override]
        return _AcAxisState()

    def _axis_law(self, ax: int) -> _AxisLaw:
        """``AC_PID::update_all`` plus FF on one axis: the target, error and derivative filters
        (the first step after a reset takes the target and error as they are, D = 0), the
        integrator (clamp; zero while landed), ``u = kp E + kd D + I + kff T``."""
        m: ArduCopterLoopModel = self.model  # type: ignore[assignment]
        h = self._h
        at, ae, ad = (lowpass_alpha(h, m.filt_t_hz[ax]), lowpass_alpha(h, m.filt_e_hz[ax]),
                      lowpass_alpha(h, m.filt_d_hz[ax]))
        kp, ki, kd, ff, imax = m.kp[ax], m.ki[ax], m.kd[ax], m.ff[ax], m.imax[ax]
        fs = m.loop_rate_hz
        # State pairs (constant part, s coefficient), taken from the axis state by start().
        tgt = err = der = integ = (0.0, 0.0)
        s_guess = 0.0

        def start(st: _AcAxisState, guess: float) -> None:
            nonlocal tgt, err, der, integ, s_guess
            tgt, err, der, integ = (st.target, 0.0), (st.error, 0.0), (st.deriv, 0.0), (st.integ, 0.0)
            s_guess = guess

        def step(w: _Pair, wf: _Pair, s_c: float, s_d: float, landed: bool, first: bool) -> _Pair:
            nonlocal tgt, err, der, integ
            if first:
                tgt = (s_c, s_d)
                err = (s_c - wf[0], s_d - wf[1])
                der = (0.0, 0.0)
            else:
                last = err
                tgt = (tgt[0] + at * (s_c - tgt[0]), tgt[1] + at * (s_d - tgt[1]))
                err = (err[0] + ae * (tgt[0] - wf[0] - err[0]), err[1] + ae * (tgt[1] - wf[1] - err[1]))
                der = (der[0] + ad * ((err[0] - last[0]) * fs - der[0]),
                       der[1] + ad * ((err[1] - last[1]) * fs - der[1]))
            if ki != 0.0:
                nxt = (integ[0] + err[0] * ki * h, integ[1] + err[1] * ki * h)
                v = nxt[0] + nxt[1] * s_guess
                if v > imax:
                    nxt = (imax, 0.0)
                elif v < -imax:
                    nxt = (-imax, 0.0)
                integ = nxt
            else:
                integ = (0.0, 0.0)
            u = (kp * err[0] + kd * der[0] + integ[0] + ff * tgt[0],
                 kp * err[1] + kd * der[1] + integ[1] + ff * tgt[1])
            if landed:
                integ = (0.0, 0.0)
            return u

        def store(st: _AcAxisState) -> None:
            st.target, st.error, st.deriv, st.integ = tgt[0], err[0], der[0], integ[0]

        return _AxisLaw(start, step, store)
