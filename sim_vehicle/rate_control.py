"""The autopilots' multicopter rate loops, I/O-free: PX4's and ArduCopter's.

PX4: gyro filters, rate PID, yaw-torque filter, allocation, thrust curve
(:class:`Px4RateLoop`). ArduCopter: gyro filter, AC_PID rate controllers, motor mixing,
thrust curve (:class:`ArduCopterRateLoop`, below).

What PX4 (v1.14 and later) does between a SET_ATTITUDE_TARGET body-rate setpoint and the
motor outputs, with PX4's parameter names and defaults. Each piece follows a PX4 source file:

* Gyro filtering (``src/modules/sensors/vehicle_angular_velocity/VehicleAngularVelocity.cpp``,
  ``imu_gyro_parameters.yaml``): the rate the controller sees is the raw rate through a
  second-order Butterworth low-pass at IMU_GYRO_CUTOFF (default 40 Hz); the angular
  acceleration for the D term is the raw rate's backward difference times the sample rate
  through a second-order Butterworth at IMU_DGYRO_CUTOFF (default 20 Hz). The filter is
  ``math::LowPassFilter2p`` (``src/lib/mathlib/math/filter/LowPassFilter2p.hpp``): bilinear
  transform with pre-warping, Direct Form II, disabled (pass-through) for a cutoff <= 0 or
  >= half the sample rate.
* Rate PID (``src/lib/rate_control/rate_control.cpp``, ``RateControl::update``, gains set in
  ``src/modules/mc_rate_control/MulticopterRateControl.cpp``), per FRD axis, normalized torque::

      e = w_sp - w_filtered
      u = K P e + I - K D a_filtered + FF w_sp          (K scales P, I, D; not FF)
      I += i_factor K I_gain e dt, clamped to [-INT_LIM, INT_LIM], i_factor = max(0, 1 - (e / 400 deg/s)^2)

  the integrator is frozen while landed, and an axis whose torque the allocator could not
  deliver last cycle does not integrate further in that direction (PX4 feeds back
  ``control_allocator_status.unallocated_torque``). Defaults
  (``src/modules/mc_rate_control/mc_rate_control_params.yaml``): roll/pitch P 0.15, I 0.2,
  D 0.003, FF 0, K 1, INT_LIM 0.3; yaw P 0.2, I 0.1, D 0, FF 0, K 1, INT_LIM 0.3.
* Yaw torque low-pass MC_YAW_TQ_CUTOFF (default 2 Hz): ``AlphaFilter`` on the yaw output,
  ``y += dt / (dt + 1 / (2 pi f_c)) (u - y)`` (``src/lib/mathlib/math/filter/AlphaFilter.hpp``).
* Control allocation (``src/modules/control_allocator``): effectiveness of rotor i at
  (px, py) with thrust coefficient CT and moment ratio KM (``ActuatorEffectivenessRotors``,
  axis (0, 0, -1) in FRD): roll ``-CT py``, pitch ``CT px``, yaw ``CT KM``, thrust z ``-CT``.
  Mix = pseudo-inverse, columns normalized (``ControlAllocationPseudoInverse``): roll and
  pitch by ``sqrt(max(|col_roll|^2, |col_pitch|^2) / (n / 2))``, yaw by its largest
  entry, thrust by the mean row norm. So normalized roll 1 is the torque
  ``1 / scale_roll`` [N m when CT is in N]. Saturation: ``ControlAllocationSequentialDesaturation``
  with MC_AIRMODE 0 (``mixAirmodeDisabled``): mix roll, pitch, thrust; reduce thrust only;
  desaturate with the roll, then the pitch column; add yaw and desaturate with the yaw
  column against an upper limit raised by 15 %; reduce thrust only; clip to [0, 1].
* Thrust curve THR_MDL_FAC (``src/lib/mixer_module/functions/FunctionMotors.hpp``): each
  motor's relative thrust r from the allocator becomes the signal x solving
  ``r = f x^2 + (1 - f) x``. The collective thrust setpoint is thus in relative-thrust
  space: the curve is inverted by the autopilot itself, after allocation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

Vec3 = tuple[float, float, float]

_FLT_EPSILON = 1.1920929e-07
#: PX4 ``RateControl::updateIntegral``: the I gain fades with the rate error over this [rad/s].
I_FACTOR_RATE_RADPS = math.radians(400.0)


# --- filters ------------------------------------------------------------------------------


class LowPassFilter2p:
    """Second-order Butterworth low-pass, PX4 ``math::LowPassFilter2p`` (scalar).

    Args:
        sample_hz: sample rate [Hz]; cutoff_hz: -3 dB frequency [Hz] (<= 0 or >= sample/2: pass-through).
    """

    __slots__ = ("_a1", "_a2", "_b0", "_b1", "_b2", "_d1", "_d2", "cutoff_hz", "sample_hz")

    def __init__(self, sample_hz: float, cutoff_hz: float) -> None:
        self.set_cutoff(sample_hz, cutoff_hz)

    def set_cutoff(self, sample_hz: float, cutoff_hz: float) -> None:
        """New coefficients (and cleared state), or pass-through for an invalid cutoff."""
        self._d1 = self._d2 = 0.0
        if not (sample_hz > 0.0 and 0.0 < cutoff_hz < sample_hz / 2.0
                and math.isfinite(sample_hz) and math.isfinite(cutoff_hz)):
            self.sample_hz = self.cutoff_hz = 0.0
            self._b0, self._b1, self._b2, self._a1, self._a2 = 1.0, 0.0, 0.0, 0.0, 0.0
            return
        fc = max(cutoff_hz, sample_hz * 0.001)
        self.sample_hz, self.cutoff_hz = sample_hz, fc
        ohm = math.tan(math.pi * fc / sample_hz)
        k = 2.0 * math.cos(math.pi / 4.0) * ohm
        c = 1.0 + k + ohm * ohm
        self._b0 = ohm * ohm / c
        self._b1 = 2.0 * self._b0
        self._b2 = self._b0
        self._a1 = 2.0 * (ohm * ohm - 1.0) / c
        self._a2 = (1.0 - k + ohm * ohm) / c

    @property
    def enabled(self) -> bool:
        return self.cutoff_hz > 0.0

    def apply(self, x: float) -> float:
        """One sample in, one filtered sample out (Direct Form II)."""
        d0 = x - self._d1 * self._a1 - self._d2 * self._a2
        y = d0 * self._b0 + self._d1 * self._b1 + self._d2 * self._b2
        self._d2 = self._d1
        self._d1 = d0
        return y

    def reset(self, x: float) -> float:
        """Steady state at ``x`` (PX4 ``reset``): the output is ``x`` from now on for input ``x``."""
        x = x if math.isfinite(x) else 0.0
        s = 1.0 + self._a1 + self._a2
        self._d1 = self._d2 = x / s if abs(s) > _FLT_EPSILON else x
        return self.apply(x)

    def coefficients(self) -> tuple[float, float, float, float, float]:
        """(b0, b1, b2, a1, a2) of ``H(z) = (b0 + b1 z^-1 + b2 z^-2) / (1 + a1 z^-1 + a2 z^-2)``."""
        return (self._b0, self._b1, self._b2, self._a1, self._a2)


def alpha_filter_gain(dt_s: float, cutoff_hz: float) -> float:
    """PX4 ``AlphaFilter`` weight, dt / (dt + 1 / (2 pi f_c)); 1 (pass-through) for f_c <= 0."""
    if not cutoff_hz > _FLT_EPSILON:
        return 1.0
    tau = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt_s / (dt_s + tau)


# --- parameters ---------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Px4RateParams:
    """PX4 rate-loop parameters (PX4 names in brackets; defaults from PX4's parameter files).

    Per axis (roll, pitch, yaw FRD): p [1/(rad/s)] (MC_*RATE_P), i [1/rad] (MC_*RATE_I),
    d [s/rad] (MC_*RATE_D), ff [1/(rad/s)] (MC_*RATE_FF), k [-] (MC_*RATE_K),
    int_lim [-] (MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM); every output normalized torque.

    Attributes:
        yaw_tq_cutoff_hz: MC_YAW_TQ_CUTOFF [Hz].
        gyro_cutoff_hz: IMU_GYRO_CUTOFF [Hz]; dgyro_cutoff_hz: IMU_DGYRO_CUTOFF [Hz].
        thr_mdl_fac: THR_MDL_FAC [-] in [0, 1].
    """

    p: Vec3 = (0.15, 0.15, 0.2)
    i: Vec3 = (0.2, 0.2, 0.1)
    d: Vec3 = (0.003, 0.003, 0.0)
    ff: Vec3 = (0.0, 0.0, 0.0)
    k: Vec3 = (1.0, 1.0, 1.0)
    int_lim: Vec3 = (0.3, 0.3, 0.3)
    yaw_tq_cutoff_hz: float = 2.0
    gyro_cutoff_hz: float = 40.0
    dgyro_cutoff_hz: float = 20.0
    thr_mdl_fac: float = 0.0

    @classmethod
    def from_params(cls, get: dict[str, float]) -> Px4RateParams:
        """From PX4 parameter names (missing names take PX4's defaults)."""
        d = cls()
        out: dict[str, object] = {}
        for f in fields(cls):
            names = PARAM_NAMES[f.name]
            if isinstance(names, tuple):
                cur = getattr(d, f.name)
                out[f.name] = tuple(float(get.get(n, cur[k])) for k, n in enumerate(names))
            else:
                out[f.name] = float(get.get(names, getattr(d, f.name)))
        return cls(**out)  # type: ignore[arg-type]

    def as_params(self) -> dict[str, float]:
        """PX4 parameter name -> value."""
        out: dict[str, float] = {}
        for f in fields(self):
            names = PARAM_NAMES[f.name]
            v = getattr(self, f.name)
            if isinstance(names, tuple):
                out.update(zip(names, v, strict=True))
            else:
                out[names] = v
        return out


#: Field of :class:`Px4RateParams` -> PX4 parameter name(s) (roll, pitch, yaw).
PARAM_NAMES: dict[str, str | tuple[str, str, str]] = {
    "p": ("MC_ROLLRATE_P", "MC_PITCHRATE_P", "MC_YAWRATE_P"),
    "i": ("MC_ROLLRATE_I", "MC_PITCHRATE_I", "MC_YAWRATE_I"),
    "d": ("MC_ROLLRATE_D", "MC_PITCHRATE_D", "MC_YAWRATE_D"),
    "ff": ("MC_ROLLRATE_FF", "MC_PITCHRATE_FF", "MC_YAWRATE_FF"),
    "k": ("MC_ROLLRATE_K", "MC_PITCHRATE_K", "MC_YAWRATE_K"),
    "int_lim": ("MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM"),
    "yaw_tq_cutoff_hz": "MC_YAW_TQ_CUTOFF",
    "gyro_cutoff_hz": "IMU_GYRO_CUTOFF",
    "dgyro_cutoff_hz": "IMU_DGYRO_CUTOFF",
    "thr_mdl_fac": "THR_MDL_FAC",
}

#: Accepted ranges for PARAM_SET (PX4's min/max where it declares them).
PARAM_RANGES: dict[str, tuple[float, float]] = {
    "MC_ROLLRATE_P": (0.01, 0.5), "MC_PITCHRATE_P": (0.01, 0.6), "MC_YAWRATE_P": (0.0, 0.6),
    "MC_ROLLRATE_I": (0.0, 100.0), "MC_PITCHRATE_I": (0.0, 100.0), "MC_YAWRATE_I": (0.0, 100.0),
    "MC_ROLLRATE_D": (0.0, 0.01), "MC_PITCHRATE_D": (0.0, 1.0), "MC_YAWRATE_D": (0.0, 1.0),
    "MC_ROLLRATE_FF": (0.0, 10.0), "MC_PITCHRATE_FF": (0.0, 10.0), "MC_YAWRATE_FF": (0.0, 10.0),
    "MC_ROLLRATE_K": (0.01, 5.0), "MC_PITCHRATE_K": (0.01, 5.0), "MC_YAWRATE_K": (0.01, 5.0),
    "MC_RR_INT_LIM": (0.0, 10.0), "MC_PR_INT_LIM": (0.0, 10.0), "MC_YR_INT_LIM": (0.0, 10.0),
    "MC_YAW_TQ_CUTOFF": (0.0, 10.0),
    "IMU_GYRO_CUTOFF": (0.0, 1000.0), "IMU_DGYRO_CUTOFF": (0.0, 1000.0),
    "THR_MDL_FAC": (0.0, 1.0),
}


# --- rate controller -------------------------------------------------------------------------


class RateControl:
    """PX4 ``RateControl``: PID with feed-forward on the rate error, output normalized torque."""

    __slots__ = ("_ff", "_i", "_kd", "_ki", "_kp", "_lim", "integral", "sat_neg", "sat_pos")

    def __init__(self, params: Px4RateParams) -> None:
        self.set_params(params)
        self.reset_integral()
        self.sat_pos = [False, False, False]
        self.sat_neg = [False, False, False]

    def set_params(self, params: Px4RateParams) -> None:
        k = params.k
        self._kp = tuple(k[a] * params.p[a] for a in range(3))
        self._ki = tuple(k[a] * params.i[a] for a in range(3))
        self._kd = tuple(k[a] * params.d[a] for a in range(3))
        self._ff = tuple(params.ff)
        self._lim = tuple(params.int_lim)

    def reset_integral(self) -> None:
        self.integral = [0.0, 0.0, 0.0]

    def update(self, rate: Vec3, rate_sp: Vec3, angular_accel: Vec3, dt_s: float, landed: bool) -> Vec3:
        """Normalized torque (roll, pitch, yaw) for filtered rates, setpoint [rad/s], accel [rad/s^2]."""
        kp, ki, kd, ff, lim, ii = self._kp, self._ki, self._kd, self._ff, self._lim, self.integral
        out = []
        for a in range(3):
            e = rate_sp[a] - rate[a]
            out.append(kp[a] * e + ii[a] - kd[a] * angular_accel[a] + ff[a] * rate_sp[a])
            if not landed:
                if self.sat_pos[a]:
                    e = min(e, 0.0)
                if self.sat_neg[a]:
                    e = max(e, 0.0)
                f = e / I_FACTOR_RATE_RADPS
                f = max(0.0, 1.0 - f * f)
                v = ii[a] + f * ki[a] * e * dt_s
                if math.isfinite(v):
                    ii[a] = -lim[a] if v < -lim[a] else (lim[a] if v > lim[a] else v)
        return (out[0], out[1], out[2])


# --- control allocation -------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class Rotor:
    """One rotor as PX4's CA_ROTOR{i}_* parameters describe it (FRD, thrust along -z).

    Attributes:
        px_m, py_m: position of the rotor relative to the centre of mass [m] (CA_ROTORi_PX/PY).
        ct_n: thrust coefficient [N] at relative thrust 1 (CA_ROTORi_CT).
        km_m: moment ratio [m], yaw moment = km * thrust; > 0 for a CCW rotor (CA_ROTORi_KM).
    """

    px_m: float
    py_m: float
    ct_n: float
    km_m: float


def effectiveness_matrix(rotors: tuple[Rotor, ...]) -> np.ndarray:
    """6 x n effectiveness (roll, pitch, yaw torque [N m]; Fx, Fy, Fz [N]) per unit relative thrust."""
    e = np.zeros((6, len(rotors)))
    for i, r in enumerate(rotors):
        e[0, i] = -r.ct_n * r.py_m
        e[1, i] = r.ct_n * r.px_m
        e[2, i] = r.ct_n * r.km_m
        e[5, i] = -r.ct_n
    return e


class ControlAllocator:
    """PX4 multirotor allocation: normalized pseudo-inverse and sequential desaturation (MC_AIRMODE 0).

    Args:
        rotors: the rotors (PX4 order).

    Attributes:
        scale: PX4's ``_control_allocation_scale`` (roll, pitch, yaw, thrust x, y, z): a
            normalized command c on an axis is the physical quantity ``c / scale``.
        torque_per_unit_nm: (1 / scale_roll, 1 / scale_pitch, 1 / scale_yaw) [N m].
    """

    def __init__(self, rotors: tuple[Rotor, ...]) -> None:
        if len(rotors) < 4:
            raise ValueError("a multirotor needs at least 4 rotors")
        self.rotors = tuple(rotors)
        self.n = len(rotors)
        e = effectiveness_matrix(self.rotors)
        mix = np.linalg.pinv(e)
        n = self.n
        scale = np.ones(6)
        rp = max(float(mix[:, 0] @ mix[:, 0]), float(mix[:, 1] @ mix[:, 1]))
        scale[0] = scale[1] = math.sqrt(rp / (n / 2.0))
        scale[2] = float(mix[:, 2].max())
        norms = np.linalg.norm(mix[:, 3:6], axis=1)
        nz = norms > _FLT_EPSILON
        scale[3:6] = float(norms[nz].mean()) if nz.any() else 1.0
        for j in range(6):
            if scale[j] > _FLT_EPSILON:
                mix[:, j] /= scale[j]
        mix[np.abs(mix) < 1e-3] = 0.0
        self.effectiveness = e
        self.mix = mix
        self.scale = tuple(float(s) for s in scale)
        self.torque_per_unit_nm: Vec3 = (1.0 / self.scale[0], 1.0 / self.scale[1], 1.0 / self.scale[2])
        self._cols = [tuple(float(v) for v in mix[:, j]) for j in range(6)]
        self._eff = [tuple(float(v) for v in e[j, :]) for j in range(6)]
        #: unallocated (setpoint - achieved) normalized torque of the last allocation.
        self.unallocated: Vec3 = (0.0, 0.0, 0.0)

    @staticmethod
    def _gain(vec: tuple[float, ...], act: list[float], lo: float, hi: float) -> float:
        k_min = k_max = 0.0
        for i, v in enumerate(vec):
            if abs(v) < 0.2:  # PX4: do not desaturate with a weak actuator
                continue
            a = act[i]
            if a < lo:
                k = (lo - a) / v
                k_min = min(k_min, k)
                k_max = max(k_max, k)
            if a > hi:
                k = (hi - a) / v
                k_min = min(k_min, k)
                k_max = max(k_max, k)
        return k_min + k_max

    def _desaturate(self, act: list[float], vec: tuple[float, ...], lo: float, hi: float,
                    increase_only: bool = False) -> None:
        g = self._gain(vec, act, lo, hi)
        if increase_only and g < 0.0:
            return
        for i, v in enumerate(vec):
            act[i] += g * v
        g = 0.5 * self._gain(vec, act, lo, hi)
        for i, v in enumerate(vec):
            act[i] += g * v

    def allocate(self, torque_norm: Vec3, thrust_norm: float) -> list[float]:
        """Relative thrust of each rotor in [0, 1] for a normalized torque and collective thrust [0, 1]."""
        cr, cp, cy, _, _, cz = self._cols
        tr, tp, ty = torque_norm
        fz = -thrust_norm
        act = [cr[i] * tr + cp[i] * tp + cz[i] * fz for i in range(self.n)]
        self._desaturate(act, cz, 0.0, 1.0, increase_only=True)
        self._desaturate(act, cr, 0.0, 1.0)
        self._desaturate(act, cp, 0.0, 1.0)
        for i in range(self.n):
            act[i] += cy[i] * ty
        self._desaturate(act, cy, 0.0, 1.15)
        self._desaturate(act, cz, 0.0, 1.0, increase_only=True)
        act = [0.0 if a < 0.0 else (1.0 if a > 1.0 else a) for a in act]
        s = self.scale
        achieved = [s[j] * sum(self._eff[j][i] * act[i] for i in range(self.n)) for j in range(3)]
        self.unallocated = (tr - achieved[0], tp - achieved[1], ty - achieved[2])
        return act

    def saturation_flags(self) -> tuple[list[bool], list[bool]]:
        """(positive, negative) saturation per axis from the last allocation; PX4 MulticopterRateControl."""
        u = self.unallocated
        pos = [False, False, False]
        neg = [False, False, False]
        if u[0] * u[0] + u[1] * u[1] + u[2] * u[2] >= 1e-6:  # torque_setpoint_achieved false
            for a in range(3):
                if u[a] > _FLT_EPSILON:
                    pos[a] = True
                elif u[a] < -_FLT_EPSILON:
                    neg[a] = True
        return pos, neg


def thrust_curve_signal(rel_thrust: float, factor: float) -> float:
    """Motor signal x in [0, 1] for a relative thrust r: ``r = f x^2 + (1 - f) x`` solved for x (PX4)."""
    if factor > _FLT_EPSILON and factor <= 1.0 and rel_thrust > _FLT_EPSILON:
        b = 1.0 - factor
        t1 = b / (2.0 * factor)
        return -t1 + math.sqrt(t1 * t1 + rel_thrust / factor)
    return rel_thrust


def thrust_curve(signal: float, factor: float) -> float:
    """Relative thrust ``f x^2 + (1 - f) x`` of a motor signal x (the model THR_MDL_FAC describes)."""
    return factor * signal * signal + (1.0 - factor) * signal


# --- the whole loop ------------------------------------------------------------------------------


class Px4RateLoop:
    """Gyro filters, RateControl, yaw-torque filter, allocation and thrust curve, run at the gyro rate.

    Args:
        params: the rate-loop parameters.
        rotors: the rotors (allocation geometry).
        sample_hz: the rate the loop runs at (gyro samples) [Hz].
    """

    def __init__(self, params: Px4RateParams, rotors: tuple[Rotor, ...], sample_hz: float) -> None:
        self.sample_hz = float(sample_hz)
        self.allocator = ControlAllocator(rotors)
        self.rate_control = RateControl(params)
        self._gyro = [LowPassFilter2p(sample_hz, params.gyro_cutoff_hz) for _ in range(3)]
        self._dgyro = [LowPassFilter2p(sample_hz, params.dgyro_cutoff_hz) for _ in range(3)]
        self.params = params
        self.torque_norm: Vec3 = (0.0, 0.0, 0.0)
        self.actuators: list[float] = [0.0] * self.allocator.n
        self._prev_raw: Vec3 | None = None
        self._yaw_y = 0.0

    def set_params(self, params: Px4RateParams) -> None:
        """New parameters (filters re-designed; integrator kept, as PX4 does on a parameter update)."""
        self.params = params
        self.rate_control.set_params(params)
        for f in self._gyro:
            f.set_cutoff(self.sample_hz, params.gyro_cutoff_hz)
        for f in self._dgyro:
            f.set_cutoff(self.sample_hz, params.dgyro_cutoff_hz)
        self._prev_raw = None

    def reset(self) -> None:
        """Clear the integrator, the yaw filter and the gyro filter history (next sample re-seeds them)."""
        self.rate_control.reset_integral()
        self.rate_control.sat_pos = [False, False, False]
        self.rate_control.sat_neg = [False, False, False]
        self._prev_raw = None
        self._yaw_y = 0.0
        self.torque_norm = (0.0, 0.0, 0.0)

    def filter_gyro(self, rates_raw_radps: Vec3) -> tuple[Vec3, Vec3]:
        """(filtered rates [rad/s], filtered angular acceleration [rad/s^2]) for one raw gyro sample."""
        prev = self._prev_raw
        fs = self.sample_hz
        if prev is None:
            w = tuple(self._gyro[a].reset(rates_raw_radps[a]) for a in range(3))
            acc = tuple(self._dgyro[a].reset(0.0) for a in range(3))
        else:
            w = tuple(self._gyro[a].apply(rates_raw_radps[a]) for a in range(3))
            acc = tuple(self._dgyro[a].apply((rates_raw_radps[a] - prev[a]) * fs) for a in range(3))
        self._prev_raw = rates_raw_radps
        return w, acc  # type: ignore[return-value]

    def step(self, rates_raw_radps: Vec3, rates_sp_radps: Vec3, thrust_norm: float,
             landed: bool) -> list[float]:
        """One loop iteration: motor signals in [0, 1] (after the thrust curve), PX4 rotor order."""
        dt = 1.0 / self.sample_hz
        w, acc = self.filter_gyro(rates_raw_radps)
        rc = self.rate_control
        rc.sat_pos, rc.sat_neg = self.allocator.saturation_flags()
        u = rc.update(w, rates_sp_radps, acc, dt, landed)
        al = alpha_filter_gain(dt, self.params.yaw_tq_cutoff_hz)
        self._yaw_y += al * (u[2] - self._yaw_y)
        tq = (u[0] if math.isfinite(u[0]) else 0.0, u[1] if math.isfinite(u[1]) else 0.0,
              self._yaw_y if math.isfinite(self._yaw_y) else 0.0)
        if not math.isfinite(self._yaw_y):
            self._yaw_y = 0.0
        self.torque_norm = tq
        th = thrust_norm if math.isfinite(thrust_norm) else 0.0
        act = self.allocator.allocate(tq, min(max(th, 0.0), 1.0))
        self.actuators = act
        fac = self.params.thr_mdl_fac
        return [thrust_curve_signal(a, fac) for a in act]


def quad_x_rotors(arm_length_m: float, ct_n: float, km_m: float) -> tuple[Rotor, ...]:
    """PX4 ``quad_x`` rotor order: front right CCW, rear left CCW, front left CW, rear right CW."""
    a = arm_length_m / math.sqrt(2.0)
    return (Rotor(a, a, ct_n, km_m), Rotor(-a, -a, ct_n, km_m),
            Rotor(a, -a, ct_n, -km_m), Rotor(-a, a, ct_n, -km_m))


def speed_linear_esc_factor(rotor_speed_min_radps: float, rotor_speed_max_radps: float) -> float:
    """THR_MDL_FAC that models a speed-linear ESC exactly: (1 - r) / (1 + r), r = w_min / w_max.

    With w = w_min + x (w_max - w_min) and thrust k_f w^2, the thrust above idle relative to
    its range is ``(F - F_min) / (F_max - F_min) = f x^2 + (1 - f) x`` with f = (1 - r) / (1 + r).
    """
    r = rotor_speed_min_radps / rotor_speed_max_radps
    return (1.0 - r) / (1.0 + r)


# --- ArduCopter ------------------------------------------------------------------------------------


def lowpass_alpha(dt_s: float, cutoff_hz: float) -> float:
    """ArduPilot ``calc_lowpass_alpha_dt``: dt / (dt + 1 / (2 pi f_c)); 1 (no filter) for f_c <= 0."""
    if not (dt_s > 0.0 and cutoff_hz > 0.0):
        return 1.0
    rc = 1.0 / (2.0 * math.pi * cutoff_hz)
    return dt_s / (dt_s + rc)


@dataclass(frozen=True, slots=True)
class ArduCopterRateParams:
    """ArduCopter rate-loop parameters (ArduPilot names in brackets), defaults from its source.

    Per axis (roll, pitch, yaw FRD; ATC_RAT_RLL_*, ATC_RAT_PIT_*, ATC_RAT_YAW_*): p, i, d, ff
    (_P, _I, _D, _FF), imax (_IMAX), filt_t_hz / filt_e_hz / filt_d_hz (_FLTT, _FLTE, _FLTD:
    target, error and derivative low-pass cutoffs [Hz], 0 = off), each output normalized.
    Defaults (``libraries/AC_AttitudeControl/AC_AttitudeControl_Multi.h`` and its constructor's
    AC_PID arguments): roll/pitch P 0.135, I 0.135, D 0.0036, FF 0, IMAX 0.5, FLTT 20, FLTE 0,
    FLTD 20; yaw P 0.18, I 0.018, D 0, FF 0, IMAX 0.5, FLTT 20, FLTE 2.5, FLTD 0.

    Attributes:
        gyro_filter_hz: INS_GYRO_FILTER [Hz] (second-order low-pass on the gyro, default 20).
        thst_expo: MOT_THST_EXPO [-] (ArduCopter's thrust curve, same form as THR_MDL_FAC).
    """

    p: Vec3 = (0.135, 0.135, 0.18)
    i: Vec3 = (0.135, 0.135, 0.018)
    d: Vec3 = (0.0036, 0.0036, 0.0)
    ff: Vec3 = (0.0, 0.0, 0.0)
    imax: Vec3 = (0.5, 0.5, 0.5)
    filt_t_hz: Vec3 = (20.0, 20.0, 20.0)
    filt_e_hz: Vec3 = (0.0, 0.0, 2.5)
    filt_d_hz: Vec3 = (20.0, 20.0, 0.0)
    gyro_filter_hz: float = 20.0
    thst_expo: float = 0.65

    def as_params(self) -> dict[str, float]:
        """ArduPilot parameter name -> value."""
        out: dict[str, float] = {}
        for a, ax in enumerate(("RLL", "PIT", "YAW")):
            for field_name, suffix in AC_PID_FIELDS:
                out[f"ATC_RAT_{ax}_{suffix}"] = getattr(self, field_name)[a]
        out["INS_GYRO_FILTER"] = self.gyro_filter_hz
        out["MOT_THST_EXPO"] = self.thst_expo
        return out

    @classmethod
    def from_params(cls, get: dict[str, float]) -> ArduCopterRateParams:
        """From ArduPilot parameter names (missing names take the defaults)."""
        d = cls()
        kw: dict[str, object] = {}
        for field_name, suffix in AC_PID_FIELDS:
            cur = getattr(d, field_name)
            kw[field_name] = tuple(float(get.get(f"ATC_RAT_{ax}_{suffix}", cur[a]))
                                   for a, ax in enumerate(("RLL", "PIT", "YAW")))
        kw["gyro_filter_hz"] = float(get.get("INS_GYRO_FILTER", d.gyro_filter_hz))
        kw["thst_expo"] = float(get.get("MOT_THST_EXPO", d.thst_expo))
        return cls(**kw)  # type: ignore[arg-type]


#: :class:`ArduCopterRateParams` field -> ATC_RAT_<axis>_ suffix.
AC_PID_FIELDS: tuple[tuple[str, str], ...] = (
    ("p", "P"), ("i", "I"), ("d", "D"), ("ff", "FF"), ("imax", "IMAX"),
    ("filt_t_hz", "FLTT"), ("filt_e_hz", "FLTE"), ("filt_d_hz", "FLTD"),
)
#: Accepted PARAM_SET ranges (ArduPilot's documented ranges, widened where it gives none).
AC_PARAM_RANGES: dict[str, tuple[float, float]] = {
    **{f"ATC_RAT_{ax}_{sfx}": rng for ax in ("RLL", "PIT", "YAW") for sfx, rng in (
        ("P", (0.0, 2.0)), ("I", (0.0, 2.0)), ("D", (0.0, 0.1)), ("FF", (0.0, 0.5)), ("IMAX", (0.0, 1.0)),
        ("FLTT", (0.0, 100.0)), ("FLTE", (0.0, 100.0)), ("FLTD", (0.0, 100.0)))},
    "INS_GYRO_FILTER": (0.0, 256.0),
    "MOT_THST_EXPO": (-1.0, 1.0),
}


class AcPid:
    """ArduPilot ``AC_PID::update_all`` (``libraries/AC_PID/AC_PID.cpp``), one axis, SMAX 0.

    Target and error low-passed, derivative of the filtered error low-passed, integrator that
    only shrinks while the motors report the axis limited; the feed-forward ``FF * target``
    is added by the caller (``get_ff``), as ArduCopter adds it to the motor input.
    """

    __slots__ = ("_kd", "_kff", "_ki", "_kimax", "_kp", "_ta", "_tb", "_tc", "derivative", "error",
                 "integrator", "reset_filter", "target")

    def __init__(self, p: float, i: float, d: float, ff: float, imax: float, t_hz: float, e_hz: float,
                 d_hz: float, dt_s: float) -> None:
        self._kp, self._ki, self._kd, self._kff, self._kimax = p, i, d, ff, abs(imax)
        self._ta = lowpass_alpha(dt_s, t_hz)
        self._tb = lowpass_alpha(dt_s, e_hz)
        self._tc = lowpass_alpha(dt_s, d_hz)
        self.target = self.error = self.derivative = self.integrator = 0.0
        self.reset_filter = True

    def update_all(self, target: float, measurement: float, limit: bool, dt_s: float) -> float:
        """P + I + D for a target [rad/s] and a measured rate [rad/s] (0 for non-finite input)."""
        if not (math.isfinite(target) and math.isfinite(measurement)):
            return 0.0
        if self.reset_filter:
            self.reset_filter = False
            self.target = target
            self.error = target - measurement
            self.derivative = 0.0
        else:
            error_last = self.error
            self.target += self._ta * (target - self.target)
            self.error += self._tb * ((self.target - measurement) - self.error)
            if dt_s > 0.0:
                self.derivative += self._tc * ((self.error - error_last) / dt_s - self.derivative)
        if self._ki != 0.0 and dt_s > 0.0:
            ig, e = self.integrator, self.error
            if not limit or (ig > 0.0 and e < 0.0) or (ig < 0.0 and e > 0.0):
                ig += e * self._ki * dt_s
                lim = self._kimax
                self.integrator = -lim if ig < -lim else (lim if ig > lim else ig)
        else:
            self.integrator = 0.0
        return self.error * self._kp + self.integrator + self.derivative * self._kd

    def get_ff(self) -> float:
        return self.target * self._kff


class ArduCopterRateLoop:
    """Gyro filter, ArduCopter's three rate PIDs, AP_MotorsMatrix mixing and its thrust curve.

    Mixing (``libraries/AP_Motors/AP_MotorsMatrix.cpp``): each motor's roll/pitch/yaw factors
    come from its position and spin, normalized so the largest is 0.5
    (``normalise_rpy_factors``); motor thrust = throttle + sum(factor * input). Saturation is
    a simplification of ``output_armed_stabilizing``: yaw is cut first, then roll and pitch
    scaled together, the throttle kept, and the axes cut are reported as limited (the PIDs'
    integrators then only shrink). The ``MOT_THST_EXPO`` curve inverts like THR_MDL_FAC
    (``AP_MotorsMulticopter::thrust_to_actuator`` with MOT_SPIN_MIN 0, MOT_SPIN_MAX 1).

    Args:
        params: the rate-loop parameters.
        rotors: the rotors (positions and spin from CA-style :class:`Rotor`).
        sample_hz: the rate the loop runs at [Hz].
    """

    def __init__(self, params: ArduCopterRateParams, rotors: tuple[Rotor, ...], sample_hz: float) -> None:
        self.sample_hz = float(sample_hz)
        self.params = params
        self.rotors = tuple(rotors)
        dt = 1.0 / self.sample_hz
        pr = params
        self.pids = [AcPid(pr.p[a], pr.i[a], pr.d[a], pr.ff[a], pr.imax[a], pr.filt_t_hz[a], pr.filt_e_hz[a],
                           pr.filt_d_hz[a], dt) for a in range(3)]
        self._gyro = [LowPassFilter2p(sample_hz, params.gyro_filter_hz) for _ in range(3)]
        self._fresh = True
        rf = [-r.py_m for r in rotors]
        pf = [r.px_m for r in rotors]
        yf = [1.0 if r.km_m > 0.0 else -1.0 for r in rotors]
        rp_max = max(max(abs(v) for v in rf), max(abs(v) for v in pf))
        self.roll_factor = [0.5 * v / rp_max for v in rf]
        self.pitch_factor = [0.5 * v / rp_max for v in pf]
        self.yaw_factor = [0.5 * v for v in yf]
        #: Torque [N m] of input 1 per axis for a thrust range ``ct_n`` per rotor (unsaturated).
        self.torque_per_unit_nm: Vec3 = (
            sum(-r.py_m * r.ct_n * f for r, f in zip(rotors, self.roll_factor, strict=True)),
            sum(r.px_m * r.ct_n * f for r, f in zip(rotors, self.pitch_factor, strict=True)),
            sum(r.km_m * r.ct_n * f for r, f in zip(rotors, self.yaw_factor, strict=True)),
        )
        self.limit = [False, False, False]
        self.torque_norm: Vec3 = (0.0, 0.0, 0.0)
        self.actuators: list[float] = [0.0] * len(rotors)

    def reset(self) -> None:
        """Integrators cleared and every filter re-seeded at the next sample (mode entry)."""
        for pid in self.pids:
            pid.integrator = 0.0
            pid.reset_filter = True
        self._fresh = True
        self.limit = [False, False, False]

    def mix(self, rpy: Vec3, throttle: float) -> list[float]:
        """Relative thrust per motor for roll, pitch, yaw inputs and a throttle in [0, 1]."""
        t = min(max(throttle, 0.0), 1.0)
        r, p, y = rpy
        rp = [self.roll_factor[i] * r + self.pitch_factor[i] * p for i in range(len(self.rotors))]
        yw = [self.yaw_factor[i] * y for i in range(len(self.rotors))]
        room_hi = 1.0 - t
        room_lo = t
        lim = [False, False, False]
        rp_hi = max(rp)
        rp_lo = -min(rp)
        k_rp = 1.0
        if rp_hi > room_hi or rp_lo > room_lo:
            k_rp = min(room_hi / rp_hi if rp_hi > 0.0 else 1.0, room_lo / rp_lo if rp_lo > 0.0 else 1.0)
            lim[0] = lim[1] = True
        rp = [v * k_rp for v in rp]
        k_y = 1.0
        for i in range(len(rp)):
            v = t + rp[i] + yw[i]
            if v > 1.0 and yw[i] > 0.0:
                k_y = min(k_y, max(0.0, (1.0 - t - rp[i]) / yw[i]))
            elif v < 0.0 and yw[i] < 0.0:
                k_y = min(k_y, max(0.0, (t + rp[i]) / -yw[i]))
        if k_y < 1.0:
            lim[2] = True
        self.limit = lim
        self.torque_norm = (r * k_rp, p * k_rp, y * k_y)
        return [min(max(t + rp[i] + k_y * yw[i], 0.0), 1.0) for i in range(len(rp))]

    def step(self, rates_raw_radps: Vec3, rates_sp_radps: Vec3, thrust_norm: float,
             landed: bool) -> list[float]:
        """One loop iteration: motor signals in [0, 1] (after the thrust curve)."""
        dt = 1.0 / self.sample_hz
        if self._fresh:
            w = tuple(self._gyro[a].reset(rates_raw_radps[a]) for a in range(3))
            self._fresh = False
        else:
            w = tuple(self._gyro[a].apply(rates_raw_radps[a]) for a in range(3))
        out = []
        for a in range(3):
            pid = self.pids[a]
            u = pid.update_all(rates_sp_radps[a], w[a], self.limit[a], dt) + pid.get_ff()
            if landed:
                pid.integrator = 0.0  # ArduCopter: integrators held at zero on the ground (spool/landed)
            out.append(u if math.isfinite(u) else 0.0)
        th = thrust_norm if math.isfinite(thrust_norm) else 0.0
        act = self.mix((out[0], out[1], out[2]), th)
        self.actuators = act
        return [thrust_curve_signal(v, self.params.thst_expo) for v in act]
