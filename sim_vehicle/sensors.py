"""Plant state snapshots and the seeded sensor model that turns the true state into a measured one.

:class:`PlantState` is what the plant reports (true or measured). :class:`Sensors` adds
white Gaussian noise (std per axis, from the config) to position, velocity, attitude (a small
random body-frame rotation), body rates (plus a constant bias drawn at reset) and the
accelerometer's specific force. It never modifies the true state; with every std zero it
returns the true snapshot itself (exact).

Estimator-like errors (``estimate_error_time_constant_s`` = T > 0): the published position,
velocity and attitude are an estimator's output, whose errors are correlated in time (an
EKF's error is the aiding sensors' noise low-passed by its own correction dynamics), not
white per sample. Per NED axis the position error e is a critically damped second-order
Gauss-Markov process, and the published velocity error is its derivative, so that the
published velocity is exactly the rate of the published position::

    e'' = -2 w e' - w^2 e + q eta(t),   w = 1 / T,   q = 2 sqrt(w^3) sigma_p (eta unit white)
    stationary: std(e) = sigma_p (``position_noise_std_m``), std(e') = w sigma_p
    autocorrelation: R_e(tau) = sigma_p^2 (1 + w |tau|) e^(-w |tau|)

(velocity_noise_std_mps then adds white noise on top; 0 for a smooth estimate). The attitude
error is a small body-frame rotation whose three angles are first-order Gauss-Markov
processes, R(tau) = sigma_att^2 e^(-|tau| / T) (``attitude_noise_std_rad``). Body rates and
specific force stay white (they are the IMU's samples, not the estimate). The processes are
discretised exactly (:class:`sim_vehicle.wind._SecondOrder`, the Dryden filter's
transition), start from their stationary distribution at reset and advance with every
physics step (:meth:`Sensors.advance`), whether or not the state is published, so they
depend on the sim time only.
"""

from __future__ import annotations

import math
import random
from typing import NamedTuple

from sim_vehicle.config import VehicleConfig
from sim_vehicle.wind import _SecondOrder
from ucfas_mav.core.frames import quat_multiply, quat_to_euler_zyx

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


class PlantState(NamedTuple):
    """An immutable snapshot of the vehicle (SI units). A NamedTuple: building one costs well
    under a microsecond (a frozen dataclass costs several), which matters at 1 kHz.

    Attributes:
        time_s: plant time since reset [s].
        position_ned_m: centre of mass in NED [m]; the ground is z = 0, altitude is -z.
        velocity_ned_mps: velocity in NED [m/s].
        quat_frd_to_ned: attitude quaternion (w, x, y, z) rotating FRD into NED.
        euler_rad: Z-Y-X Euler angles (roll, pitch, yaw) of FRD relative to NED [rad].
        rates_frd_radps: body rates (p, q, r) in FRD [rad/s].
        acceleration_ned_mps2: acceleration of the centre of mass in NED [m/s^2].
        specific_force_frd_mps2: accelerometer reading (acceleration minus gravity) in FRD
            [m/s^2]; (0, 0, -g) at rest, level.
        on_ground: True while the vehicle rests on the ground.
    """

    time_s: float
    position_ned_m: Vec3
    velocity_ned_mps: Vec3
    quat_frd_to_ned: Quat
    euler_rad: Vec3
    rates_frd_radps: Vec3
    acceleration_ned_mps2: Vec3
    specific_force_frd_mps2: Vec3
    on_ground: bool

    def is_finite(self) -> bool:
        """True when every number is finite."""
        vals = (self.time_s, *self.position_ned_m, *self.velocity_ned_mps, *self.quat_frd_to_ned,
                *self.euler_rad, *self.rates_frd_radps, *self.acceleration_ned_mps2,
                *self.specific_force_frd_mps2)
        return all(math.isfinite(v) for v in vals)


class Sensors:
    """Seeded measurement noise (and gyro bias) on a :class:`PlantState`.

    Args:
        config: noise standard deviations (``*_noise_std_*``, ``rates_bias_std_radps``).
        seed: seed of the noise stream.

    Attributes:
        rates_bias_frd_radps: the constant gyro bias of this run [rad/s].
    """

    __slots__ = ("_acc", "_att", "_att_a", "_att_b", "_att_dt", "_att_err", "_bias_std", "_gm_rng",
                 "_pos", "_pos_gm", "_pos_scale", "_rate", "_rng", "_tau", "_vel", "correlated", "enabled",
                 "rates_bias_frd_radps")

    def __init__(self, config: VehicleConfig, seed: int = 0) -> None:
        self._pos = config.position_noise_std_m
        self._vel = config.velocity_noise_std_mps
        self._att = config.attitude_noise_std_rad
        self._rate = config.rates_noise_std_radps
        self._acc = config.accel_noise_std_mps2
        self._bias_std = config.rates_bias_std_radps
        self.enabled = any(s > 0.0 for s in (self._pos, self._vel, self._att, self._rate, self._acc,
                                             self._bias_std))
        self._tau = config.estimate_error_time_constant_s
        #: position/velocity and attitude errors are the Gauss-Markov processes (advance() each step)
        self.correlated = self._tau > 0.0 and (self._pos > 0.0 or self._att > 0.0)
        tau = self._tau if self._tau > 0.0 else 1.0
        self._pos_gm = tuple(_SecondOrder(tau, 1.0) for _ in range(3))
        self._pos_scale = self._pos / math.sqrt(tau ** 3 / 4.0)  # e = scale * x1, e' = scale * x2
        self._att_err = [0.0, 0.0, 0.0]
        self._att_dt = -1.0
        self._att_a = self._att_b = 0.0
        self.reset(seed)

    def reset(self, seed: int) -> None:
        """Restart the noise stream, draw a new gyro bias, restart the estimate errors stationary."""
        self._rng = random.Random(seed)
        b = self._bias_std
        if b > 0.0:
            g = self._rng.gauss
            self.rates_bias_frd_radps: Vec3 = (g(0.0, b), g(0.0, b), g(0.0, b))
        else:
            self.rates_bias_frd_radps = (0.0, 0.0, 0.0)
        # A separate stream, so the white noise (drawn per published sample) does not shift it.
        self._gm_rng = random.Random(self._rng.getrandbits(63))
        if self.correlated:
            for gm in self._pos_gm:
                gm.start(self._gm_rng)
            g = self._gm_rng.gauss
            self._att_err = [g(0.0, self._att), g(0.0, self._att), g(0.0, self._att)]

    def advance(self, dt_s: float) -> None:
        """Advance the estimate errors by ``dt_s`` [s] (exact transition; no-op unless correlated)."""
        if not self.correlated:
            return
        g = self._gm_rng.gauss
        for gm in self._pos_gm:
            gm.step(dt_s, g(0.0, 1.0), g(0.0, 1.0))
        if self._att > 0.0:
            if dt_s != self._att_dt:
                self._att_dt = dt_s
                self._att_a = math.exp(-dt_s / self._tau)
                self._att_b = self._att * math.sqrt(-math.expm1(-2.0 * dt_s / self._tau))
            a, b, e = self._att_a, self._att_b, self._att_err
            e[0] = a * e[0] + b * g(0.0, 1.0)
            e[1] = a * e[1] + b * g(0.0, 1.0)
            e[2] = a * e[2] + b * g(0.0, 1.0)

    def estimate_error(self) -> tuple[Vec3, Vec3, Vec3]:
        """Current (position NED [m], velocity NED [m/s], attitude FRD [rad]) estimate errors of
        the Gauss-Markov model (zeros unless correlated)."""
        if not self.correlated:
            return (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        k = self._pos_scale
        px, py, pz = self._pos_gm
        e = self._att_err
        return ((k * px.x1, k * py.x1, k * pz.x1), (k * px.x2, k * py.x2, k * pz.x2), (e[0], e[1], e[2]))

    def measure(self, truth: PlantState) -> PlantState:
        """A noisy copy of ``truth`` (``truth`` itself when the sensors are exact)."""
        if not self.enabled:
            return truth
        g = self._rng.gauss
        px, py, pz = truth.position_ned_m
        vx, vy, vz = truth.velocity_ned_mps
        if self.correlated:
            (epx, epy, epz), (evx, evy, evz), att_err = self.estimate_error()
            pos = (px + epx, py + epy, pz + epz)
            s = self._vel
            if s > 0.0:
                evx, evy, evz = evx + g(0.0, s), evy + g(0.0, s), evz + g(0.0, s)
            vel = (vx + evx, vy + evy, vz + evz)
        else:
            att_err = None
            s = self._pos
            pos = (px + g(0.0, s), py + g(0.0, s), pz + g(0.0, s)) if s > 0.0 else truth.position_ned_m
            s = self._vel
            vel = (vx + g(0.0, s), vy + g(0.0, s), vz + g(0.0, s)) if s > 0.0 else truth.velocity_ned_mps
        s = self._att
        if s > 0.0:
            ex, ey, ez = att_err if att_err is not None else (g(0.0, s), g(0.0, s), g(0.0, s))
            angle = math.sqrt(ex * ex + ey * ey + ez * ez)
            if angle > 0.0:
                k = math.sin(0.5 * angle) / angle
                dq = (math.cos(0.5 * angle), ex * k, ey * k, ez * k)
            else:
                dq = (1.0, 0.0, 0.0, 0.0)
            quat = quat_multiply(truth.quat_frd_to_ned, dq)
            euler = quat_to_euler_zyx(quat)
        else:
            quat, euler = truth.quat_frd_to_ned, truth.euler_rad
        s = self._rate
        bx, by, bz = self.rates_bias_frd_radps
        rx, ry, rz = truth.rates_frd_radps
        if s > 0.0:
            rates = (rx + bx + g(0.0, s), ry + by + g(0.0, s), rz + bz + g(0.0, s))
        else:
            rates = (rx + bx, ry + by, rz + bz)
        s = self._acc
        fx, fy, fz = truth.specific_force_frd_mps2
        sf = (fx + g(0.0, s), fy + g(0.0, s), fz + g(0.0, s)) if s > 0.0 else truth.specific_force_frd_mps2
        return PlantState(
            time_s=truth.time_s,
            position_ned_m=pos,
            velocity_ned_mps=vel,
            quat_frd_to_ned=quat,
            euler_rad=euler,
            rates_frd_radps=rates,
            acceleration_ned_mps2=truth.acceleration_ned_mps2,
            specific_force_frd_mps2=sf,
            on_ground=truth.on_ground,
        )
