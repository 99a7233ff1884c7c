"""Plant state snapshots and the seeded sensor model that turns the true state into a measured one.

:class:`PlantState` is what the plant reports (true or measured). :class:`Sensors` adds
white Gaussian noise (std per axis, from the config) to position, velocity, attitude (a small
random body-frame rotation), body rates (plus a constant bias drawn at reset) and the
accelerometer's specific force. It never modifies the true state; with every std zero it
returns the true snapshot itself (exact).
"""

from __future__ import annotations

import math
import random
from typing import NamedTuple

from sim_vehicle.config import VehicleConfig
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

    __slots__ = ("_acc", "_att", "_bias_std", "_pos", "_rate", "_rng", "_vel", "enabled",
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
        self.reset(seed)

    def reset(self, seed: int) -> None:
        """Restart the noise stream and draw a new gyro bias."""
        self._rng = random.Random(seed)
        b = self._bias_std
        if b > 0.0:
            g = self._rng.gauss
            self.rates_bias_frd_radps: Vec3 = (g(0.0, b), g(0.0, b), g(0.0, b))
        else:
            self.rates_bias_frd_radps = (0.0, 0.0, 0.0)

    def measure(self, truth: PlantState) -> PlantState:
        """A noisy copy of ``truth`` (``truth`` itself when the sensors are exact)."""
        if not self.enabled:
            return truth
        g = self._rng.gauss
        s = self._pos
        px, py, pz = truth.position_ned_m
        pos = (px + g(0.0, s), py + g(0.0, s), pz + g(0.0, s)) if s > 0.0 else truth.position_ned_m
        s = self._vel
        vx, vy, vz = truth.velocity_ned_mps
        vel = (vx + g(0.0, s), vy + g(0.0, s), vz + g(0.0, s)) if s > 0.0 else truth.velocity_ned_mps
        s = self._att
        if s > 0.0:
            ex, ey, ez = g(0.0, s), g(0.0, s), g(0.0, s)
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
