"""An EKF2-like navigation filter: IMU-driven prediction, external-vision position and yaw fusion.

I/O-free (numbers in, numbers out), like PX4's ``src/modules/ekf2/EKF/ekf.cpp`` beside the
module that wires it (:mod:`sim_vehicle.navigation` runs it on the vehicle's sensor samples).

State (nominal, NED / FRD, SI): position ``p`` [m], velocity ``v`` [m/s], attitude ``q`` (w, x,
y, z) rotating FRD into NED, gyro bias ``b_g`` [rad/s], accelerometer bias ``b_a`` [m/s^2]. The
covariance is kept on the 15-element error state ``dx = (dp, dv, dth, db_g, db_a)``, with the
attitude error a body-frame rotation, q_true = q (x) Exp(dth) (an error-state EKF; EKF2 keeps
the same quantities, its attitude error being a rotation vector since v1.14).

Prediction over one filter period ``dt`` from the IMU's integrated delta angle ``da`` [rad] and
delta velocity ``dv_m`` [m/s] (FRD; EKF2 downsamples the IMU to ``EKF2_PREDICT_US``)::

    da' = da - b_g dt,  dv' = dv_m - b_a dt,  R = R(q),  g = (0, 0, g)
    p <- p + v dt + 1/2 (R dv' + g dt) dt,  v <- v + R dv' + g dt,  q <- q (x) Exp(da')

    F = [[I, I dt, -1/2 R [dv']x dt,  0,          -1/2 R dt^2],
         [0, I,    -R [dv']x,         0,          -R dt      ],
         [0, 0,    Exp(da')^T,        -J_r dt,    0          ],
         [0, 0,    0,                 I,          0          ],
         [0, 0,    0,                 0,          I          ]]
    Q = diag(0, (sigma_a dt)^2 I, (sigma_g dt)^2 I, (sigma_bg dt)^2 I, (sigma_ba dt)^2 I)

with EKF2's discretisation of its noise parameters (``covariance.cpp``: the delta-velocity
variance is ``sq(EKF2_ACC_NOISE * dt)``, the delta-angle one ``sq(EKF2_GYR_NOISE * dt)``, the bias
increments ``sq(EKF2_*_B_NOISE * dt)``). ``[a]x`` is the cross-product matrix, J_r the right
Jacobian of SO(3) at da' (EKF2 takes it as I; it differs from I by |da'| / 2, under 1e-3 here).

Fusion (EKF2 ``ev_pos_control.cpp`` / ``ev_yaw_control.cpp``): each position axis and the yaw
as a scalar update, with the measurement variance the sample's own floored by the parameter
(``EKF2_EV_NOISE_MD = 0``: ``max(var, EKF2_EVP_NOISE^2)``), an innovation gate of
``EKF2_EVP_GATE`` standard deviations, the Joseph-form covariance update, and the error injected
into the nominal state (the covariance reset Jacobian of the attitude injection is taken as I,
as EKF2 does). Yaw is the Z-Y-X yaw; its derivative with respect to a body-frame rotation is
``(0, sin(roll) / cos(pitch), cos(roll) / cos(pitch))``.

Defaults (:class:`Ekf2Params`) are PX4's, from ``src/modules/ekf2/module.yaml``
(EKF2_PREDICT_US 10000, EKF2_GYR_NOISE 0.015 rad/s, EKF2_ACC_NOISE 0.35 m/s^2, EKF2_ANGERR_INIT
0.1 rad), ``params_gyro_bias.yaml`` (EKF2_GYR_B_NOISE 0.001 rad/s^2, EKF2_GBIAS_INIT 0.1 rad/s,
EKF2_GYR_B_LIM 0.15 rad/s), ``params_accel_bias.yaml`` (EKF2_ACC_B_NOISE 0.003 m/s^3,
EKF2_ABIAS_INIT 0.2 m/s^2, EKF2_ABL_LIM 0.4 m/s^2) and ``params_external_vision.yaml``
(EKF2_EVP_NOISE 0.1 m, EKF2_EVA_NOISE 0.1 rad, EKF2_EVP_GATE 5 SD, EKF2_EV_DELAY 0 ms).

Not modelled: EKF2's delayed-time horizon and output-predictor smoothing (with EKF2_EV_DELAY = 0
the fusion happens at the current time; the published state is the filter's state propagated
with each IMU sample since the last filter period, see :class:`OutputPredictor`), the
accelerometer-bias learning inhibitors (EKF2_ABL_ACCLIM / GYRLIM), gravity-vector fusion,
magnetometer, baro and GNSS.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ucfas_mav.core.frames import quat_multiply, quat_rotate, wrap_pi

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

__all__ = ["Ekf2Params", "ErrorStateEkf", "OutputPredictor", "quat_exp", "quat_log", "yaw_of"]

#: Error-state slices: position, velocity, attitude, gyro bias, accelerometer bias.
P_, V_, TH_, BG_, BA_ = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
N_STATES = 15


@dataclass(frozen=True, slots=True)
class Ekf2Params:
    """Filter tuning, PX4 EKF2 names in the comments (defaults are PX4's; see the module doc).

    Attributes:
        predict_period_s: filter period (EKF2_PREDICT_US) [s].
        gyro_noise_radps: delta-angle noise (EKF2_GYR_NOISE) [rad/s].
        accel_noise_mps2: delta-velocity noise (EKF2_ACC_NOISE) [m/s^2].
        gyro_bias_noise_radps2: gyro bias process noise (EKF2_GYR_B_NOISE) [rad/s^2].
        accel_bias_noise_mps3: accelerometer bias process noise (EKF2_ACC_B_NOISE) [m/s^3].
        vision_position_noise_m: position noise floor (EKF2_EVP_NOISE) [m].
        vision_yaw_noise_rad: yaw noise floor (EKF2_EVA_NOISE) [rad].
        vision_position_gate_sd: position innovation gate (EKF2_EVP_GATE) [SD].
        tilt_init_rad: initial tilt uncertainty (EKF2_ANGERR_INIT) [rad].
        gyro_bias_init_radps: initial gyro bias uncertainty (EKF2_GBIAS_INIT) [rad/s].
        accel_bias_init_mps2: initial accelerometer bias uncertainty (EKF2_ABIAS_INIT) [m/s^2].
        velocity_init_mps: initial velocity uncertainty [m/s] (EKF2 starts it at the GNSS
            velocity noise, EKF2_GPS_V_NOISE 0.5 m/s).
        gyro_bias_limit_radps: gyro bias clamp (EKF2_GYR_B_LIM) [rad/s].
        accel_bias_limit_mps2: accelerometer bias clamp (EKF2_ABL_LIM) [m/s^2].
        estimate_accel_bias: EKF2_IMU_CTRL bit 1 (off: the accelerometer-bias states are frozen).
    """

    predict_period_s: float = 0.010
    gyro_noise_radps: float = 0.015
    accel_noise_mps2: float = 0.35
    gyro_bias_noise_radps2: float = 0.001
    accel_bias_noise_mps3: float = 0.003
    vision_position_noise_m: float = 0.1
    vision_yaw_noise_rad: float = 0.1
    vision_position_gate_sd: float = 5.0
    tilt_init_rad: float = 0.1
    gyro_bias_init_radps: float = 0.1
    accel_bias_init_mps2: float = 0.2
    velocity_init_mps: float = 0.5
    gyro_bias_limit_radps: float = 0.15
    accel_bias_limit_mps2: float = 0.4
    estimate_accel_bias: bool = True


def quat_exp(rx: float, ry: float, rz: float) -> Quat:
    """Exp of a rotation vector [rad] as a unit quaternion (w, x, y, z)."""
    a2 = rx * rx + ry * ry + rz * rz
    if a2 < 1e-12:
        return (1.0 - a2 / 8.0, 0.5 * rx, 0.5 * ry, 0.5 * rz)
    a = math.sqrt(a2)
    k = math.sin(0.5 * a) / a
    return (math.cos(0.5 * a), k * rx, k * ry, k * rz)


def quat_log(q: Quat) -> Vec3:
    """Rotation vector [rad] of a unit quaternion (the shorter way round)."""
    w, x, y, z = q
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-9:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    k = 2.0 * math.atan2(n, w) / n
    return (k * x, k * y, k * z)


def _qnorm(q: Quat) -> Quat:
    w, x, y, z = q
    n = 1.0 / math.sqrt(w * w + x * x + y * y + z * z)
    return (w * n, x * n, y * n, z * n)


def _rot(q: Quat) -> np.ndarray:
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def _right_jacobian(phi: np.ndarray) -> np.ndarray:
    """Right Jacobian of SO(3) at the rotation vector ``phi``: Exp(phi + d) ~ Exp(phi) Exp(J_r d)."""
    a2 = float(phi @ phi)
    S = _skew(phi)
    if a2 < 1e-12:
        return np.eye(3) - 0.5 * S
    a = math.sqrt(a2)
    return np.eye(3) - (1.0 - math.cos(a)) / a2 * S + (a - math.sin(a)) / (a2 * a) * (S @ S)


def yaw_of(q: Quat) -> float:
    """Z-Y-X yaw of a quaternion rotating FRD into NED [rad]."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class ErrorStateEkf:
    """The 15-state navigation filter (see the module docstring for the equations).

    Args:
        params: tuning (default: PX4's EKF2 defaults).
        gravity_mps2: gravity along NED +z [m/s^2].

    Attributes:
        position_ned_m, velocity_ned_mps, quat_frd_to_ned, gyro_bias_frd_radps,
        accel_bias_frd_mps2: the nominal state.
        P: error-state covariance (15 x 15, numpy).
        rejected_fusions: count of samples refused by the innovation gate.
    """

    def __init__(self, params: Ekf2Params | None = None, gravity_mps2: float = 9.80665) -> None:
        self.params = params if params is not None else Ekf2Params()
        self.gravity_mps2 = float(gravity_mps2)
        self.reset((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))

    def reset(self, position_ned_m: Vec3, quat_frd_to_ned: Quat, velocity_ned_mps: Vec3 = (0.0, 0.0, 0.0),
              *, position_var_m2: float | None = None) -> None:
        """Start at the given pose with EKF2's initial covariance (tilt EKF2_ANGERR_INIT, yaw the
        yaw noise floor, biases zero with their switch-on uncertainties)."""
        pr = self.params
        self.position_ned_m: Vec3 = tuple(float(v) for v in position_ned_m)  # type: ignore[assignment]
        self.velocity_ned_mps: Vec3 = tuple(float(v) for v in velocity_ned_mps)  # type: ignore[assignment]
        self.quat_frd_to_ned: Quat = _qnorm(quat_frd_to_ned)
        self.gyro_bias_frd_radps: Vec3 = (0.0, 0.0, 0.0)
        self.accel_bias_frd_mps2: Vec3 = (0.0, 0.0, 0.0)
        pv = pr.vision_position_noise_m ** 2 if position_var_m2 is None else position_var_m2
        d = np.empty(N_STATES)
        d[P_] = pv
        d[V_] = pr.velocity_init_mps ** 2
        d[TH_] = pr.tilt_init_rad ** 2
        d[BG_] = pr.gyro_bias_init_radps ** 2
        d[BA_] = pr.accel_bias_init_mps2 ** 2 if pr.estimate_accel_bias else 0.0
        P = np.diag(d)
        # The tilt uncertainty is about the NED horizontal axes, the yaw one about NED down.
        R = _rot(self.quat_frd_to_ned)
        tilt, yaw = pr.tilt_init_rad ** 2, pr.vision_yaw_noise_rad ** 2
        P[TH_, TH_] = R.T @ np.diag([tilt, tilt, yaw]) @ R
        self.P = P
        self.rejected_fusions = 0

    # --- prediction ------------------------------------------------------------------

    def transition(self, delta_angle_frd_rad: Vec3, delta_velocity_frd_mps: Vec3,
                   dt_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(F, Q) of one prediction from the current state (see the module docstring)."""
        pr = self.params
        bg, ba = self.gyro_bias_frd_radps, self.accel_bias_frd_mps2
        da = np.array([delta_angle_frd_rad[i] - bg[i] * dt_s for i in range(3)])
        dv = np.array([delta_velocity_frd_mps[i] - ba[i] * dt_s for i in range(3)])
        R = _rot(self.quat_frd_to_ned)
        F = np.eye(N_STATES)
        eye = np.eye(3)
        Rdv = R @ _skew(dv)
        F[P_, V_] = eye * dt_s
        F[P_, TH_] = -0.5 * dt_s * Rdv
        F[V_, TH_] = -Rdv
        F[TH_, TH_] = _rot(quat_exp(*da)).T
        F[TH_, BG_] = -_right_jacobian(da) * dt_s
        if pr.estimate_accel_bias:
            F[P_, BA_] = -0.5 * dt_s * dt_s * R
            F[V_, BA_] = -dt_s * R
        q = np.zeros(N_STATES)
        q[V_] = (pr.accel_noise_mps2 * dt_s) ** 2
        q[TH_] = (pr.gyro_noise_radps * dt_s) ** 2
        q[BG_] = (pr.gyro_bias_noise_radps2 * dt_s) ** 2
        q[BA_] = (pr.accel_bias_noise_mps3 * dt_s) ** 2 if pr.estimate_accel_bias else 0.0
        return F, np.diag(q)

    def propagate_nominal(self, delta_angle_frd_rad: Vec3, delta_velocity_frd_mps: Vec3, dt_s: float) -> None:
        """Advance the nominal state only (no covariance)."""
        bg, ba = self.gyro_bias_frd_radps, self.accel_bias_frd_mps2
        dax, day, daz = (delta_angle_frd_rad[i] - bg[i] * dt_s for i in range(3))
        dvb = tuple(delta_velocity_frd_mps[i] - ba[i] * dt_s for i in range(3))
        q = self.quat_frd_to_ned
        dvn = quat_rotate(q, dvb)  # type: ignore[arg-type]
        gdt = self.gravity_mps2 * dt_s
        px, py, pz = self.position_ned_m
        vx, vy, vz = self.velocity_ned_mps
        nvx, nvy, nvz = vx + dvn[0], vy + dvn[1], vz + dvn[2] + gdt
        self.position_ned_m = (px + 0.5 * (vx + nvx) * dt_s, py + 0.5 * (vy + nvy) * dt_s,
                               pz + 0.5 * (vz + nvz) * dt_s)
        self.velocity_ned_mps = (nvx, nvy, nvz)
        self.quat_frd_to_ned = _qnorm(quat_multiply(q, quat_exp(dax, day, daz)))

    def predict(self, delta_angle_frd_rad: Vec3, delta_velocity_frd_mps: Vec3, dt_s: float) -> None:
        """One filter period: covariance F P F^T + Q (F at the start state), then the nominal state."""
        F, Q = self.transition(delta_angle_frd_rad, delta_velocity_frd_mps, dt_s)
        P = F @ self.P @ F.T + Q
        self.P = 0.5 * (P + P.T)
        self.propagate_nominal(delta_angle_frd_rad, delta_velocity_frd_mps, dt_s)

    # --- fusion ----------------------------------------------------------------------

    def _fuse_scalar(self, H: np.ndarray, innovation: float, var: float, gate_sd: float) -> bool:
        P = self.P
        PHt = P @ H
        S = float(H @ PHt) + var
        if not (S > 0.0) or innovation * innovation > gate_sd * gate_sd * S:
            self.rejected_fusions += 1
            return False
        K = PHt / S
        IKH = np.eye(N_STATES) - np.outer(K, H)
        P = IKH @ P @ IKH.T + var * np.outer(K, K)
        self.P = 0.5 * (P + P.T)
        self._inject(K * innovation)
        return True

    def _inject(self, dx: np.ndarray) -> None:
        pr = self.params
        px, py, pz = self.position_ned_m
        vx, vy, vz = self.velocity_ned_mps
        self.position_ned_m = (px + dx[0], py + dx[1], pz + dx[2])
        self.velocity_ned_mps = (vx + dx[3], vy + dx[4], vz + dx[5])
        self.quat_frd_to_ned = _qnorm(quat_multiply(self.quat_frd_to_ned, quat_exp(dx[6], dx[7], dx[8])))
        lg = pr.gyro_bias_limit_radps
        bg = self.gyro_bias_frd_radps
        self.gyro_bias_frd_radps = tuple(max(-lg, min(lg, bg[i] + dx[9 + i])) for i in range(3))  # type: ignore[assignment]
        if pr.estimate_accel_bias:
            la = pr.accel_bias_limit_mps2
            ba = self.accel_bias_frd_mps2
            self.accel_bias_frd_mps2 = tuple(max(-la, min(la, ba[i] + dx[12 + i])) for i in range(3))  # type: ignore[assignment]

    def fuse_position(self, position_ned_m: Vec3, var_m2: float = 0.0) -> int:
        """Fuse one external-vision position (NED [m]); the variance used is
        max(``var_m2``, EKF2_EVP_NOISE^2) per axis. Returns the number of axes fused."""
        r = max(float(var_m2), self.params.vision_position_noise_m ** 2)
        gate = self.params.vision_position_gate_sd
        fused = 0
        for i in range(3):
            H = np.zeros(N_STATES)
            H[i] = 1.0
            fused += self._fuse_scalar(H, float(position_ned_m[i]) - self.position_ned_m[i], r, gate)
        return fused

    def yaw_jacobian(self) -> np.ndarray:
        """d yaw / d(error state) at the current attitude (nonzero on the attitude error only)."""
        w, x, y, z = self.quat_frd_to_ned
        roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
        sp = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
        cp = math.sqrt(max(1e-12, 1.0 - sp * sp))
        H = np.zeros(N_STATES)
        H[7] = math.sin(roll) / cp
        H[8] = math.cos(roll) / cp
        return H

    def fuse_yaw(self, yaw_rad: float, var_rad2: float = 0.0) -> bool:
        """Fuse one external-vision yaw [rad] (variance floored at EKF2_EVA_NOISE^2)."""
        r = max(float(var_rad2), self.params.vision_yaw_noise_rad ** 2)
        innovation = wrap_pi(float(yaw_rad) - yaw_of(self.quat_frd_to_ned))
        return self._fuse_scalar(self.yaw_jacobian(), innovation, r, self.params.vision_position_gate_sd)


class OutputPredictor:
    """The published state between filter periods: the filter's state at its last period,
    propagated with every bias-corrected IMU sample since (EKF2's output predictor with zero
    fusion delay, without its correction smoothing)."""

    __slots__ = ("position_ned_m", "quat_frd_to_ned", "velocity_ned_mps")

    def __init__(self) -> None:
        self.position_ned_m: Vec3 = (0.0, 0.0, 0.0)
        self.velocity_ned_mps: Vec3 = (0.0, 0.0, 0.0)
        self.quat_frd_to_ned: Quat = (1.0, 0.0, 0.0, 0.0)

    def align(self, ekf: ErrorStateEkf) -> None:
        """Take the filter's state."""
        self.position_ned_m = ekf.position_ned_m
        self.velocity_ned_mps = ekf.velocity_ned_mps
        self.quat_frd_to_ned = ekf.quat_frd_to_ned

    def step(self, rates_frd_radps: Vec3, specific_force_frd_mps2: Vec3, dt_s: float,
             gravity_mps2: float) -> None:
        """Propagate by one IMU sample (bias-corrected rates [rad/s] and specific force [m/s^2])."""
        q = self.quat_frd_to_ned
        ax, ay, az = quat_rotate(q, specific_force_frd_mps2)
        vx, vy, vz = self.velocity_ned_mps
        nvx, nvy, nvz = vx + ax * dt_s, vy + ay * dt_s, vz + (az + gravity_mps2) * dt_s
        px, py, pz = self.position_ned_m
        self.position_ned_m = (px + 0.5 * (vx + nvx) * dt_s, py + 0.5 * (vy + nvy) * dt_s,
                               pz + 0.5 * (vz + nvz) * dt_s)
        self.velocity_ned_mps = (nvx, nvy, nvz)
        r = rates_frd_radps
        self.quat_frd_to_ned = _qnorm(quat_multiply(q, quat_exp(r[0] * dt_s, r[1] * dt_s, r[2] * dt_s)))
