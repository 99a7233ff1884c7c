"""Vehicle configuration of the bundled SITL quadrotor: mass, inertia, rotors, drag, wind, noise.

A :class:`VehicleConfig` is a frozen dataclass, validated on construction, loaded from and
saved to TOML (top level or a ``[vehicle]`` table; unknown keys are an error). The default
(``VehicleConfig()``, also ``profiles/default.toml``) is the seed paper's rigid body
(m = 0.625 kg, g = 9.8 m/s^2, J = diag(0.0019005, 0.0019536, 0.0036894) kg m^2) as an *ideal*
vehicle: no motor lag, no drag, no wind, no sensor noise, so the paper's experiment can be
reproduced over MAVLink. ``profiles/realistic.toml`` adds motor lag, drag, wind, gusts, noise.

Rotor model (see :mod:`sim_vehicle.rotors`): Quad-X, arm ``arm_length_m`` from the centre to
each rotor axis, rotor thrust ``k_f w^2`` [N] and yaw reaction moment ``k_m w^2`` [N m] at rotor
speed ``w`` [rad/s] in [``rotor_speed_min_radps``, ``rotor_speed_max_radps``].

Derived quantities (the scales published over MAVLink as UCF_THR_MAX, UCF_TRQ_MAX_X/Y/Z,
MPC_THR_HOVER):

* ``max_thrust_n`` = 4 k_f w_max^2: collective thrust at throttle 1.0 (thrust = throttle *
  max_thrust_n, linear).
* ``max_torque_nm`` (x, y, z): for each FRD axis, the largest torque about that axis alone
  (the other two torques zero) that the allocation delivers *exactly* while the collective
  thrust is the hover thrust m g, i.e. with no rotor leaving [F_min, F_max]
  (F = k_f w^2 at the speed limits). With a = arm / sqrt(2) (Quad-X moment arm) and the
  per-rotor hover thrust F_h = m g / 4, margin = min(F_max - F_h, F_h - F_min):
  roll, pitch: 4 a margin; yaw: 4 (k_m / k_f) margin. This is torque at normalized +-1.0:
  it is always available around hover, one axis at a time; combinations near all limits
  at once saturate and the allocation then keeps thrust, then roll/pitch, then yaw.
* ``hover_throttle`` = m g / max_thrust_n.

Default rotor numbers (a 0.625 kg quad with 0.17 m arms): k_f = 3.0e-6 N s^2,
k_m = 4.8e-8 N m s^2 (k_m / k_f = 0.016 m), w in [0, 1100] rad/s, so max thrust = 14.52 N
(2.37 x weight), hover throttle 0.422, max torque (0.736, 0.736, 0.098) N m: roll/pitch
above the paper's 0.5 N m limit, yaw ample for its yaw wave (J_z psi'' is ~1e-3 N m).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path

import tomli_w

from ucfas_mav.core.aerodynamics import AeroCoefficients, QuadXGeometry
from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.toml_file import read_toml

Vec3 = tuple[float, float, float]

PROFILES_DIR = Path(__file__).resolve().parent / "profiles"


class ConfigError(UcfasError, ValueError):
    """Raised for a vehicle configuration that is missing, malformed or non-physical."""


#: Largest wind accepted [m/s] (the strongest recorded gusts are about 110 m/s).
_MAX_WIND_MPS = 120.0
_VEC3_FIELDS = ("inertia_kgm2", "wind_ned_mps", "parasitic_drag_coeff_kgpm")


@dataclass(frozen=True, slots=True)
class VehicleConfig:
    """Physical configuration of the simulated quadrotor (all SI; frames in the names).

    Attributes:
        mass_kg: total mass [kg].
        gravity_mps2: gravitational acceleration along NED +z [m/s^2].
        inertia_kgm2: principal moments of inertia (Jx, Jy, Jz) about FRD axes [kg m^2].
        arm_length_m: distance from the centre of mass to each rotor axis [m] (Quad-X, 45 deg).
        rotor_thrust_coeff_nps2: k_f, rotor thrust = k_f w^2 [N/(rad/s)^2].
        rotor_moment_coeff_nmps2: k_m, rotor yaw reaction moment = k_m w^2 [N m/(rad/s)^2].
        rotor_speed_min_radps, rotor_speed_max_radps: rotor speed limits [rad/s].
        motor_time_constant_s: first-order lag of rotor speed to its command [s]; 0 = none.
        drag_coeff_nspm: linear drag c, force_ned = -c (v_ned - wind_ned) [N/(m/s)]; 0 = none.
        rotor_drag_coeff_kgprad, rotor_inflow_coeff_kgprad, translational_lift_coeff_kgpm,
        parasitic_drag_coeff_kgpm, ground_effect_rotor_radius_m: the aerodynamic model of
            :mod:`ucfas_mav.core.aerodynamics` (rotor H-force k_d and inflow k_z per rotor
            speed per airspeed [kg/rad], translational lift k_h [kg/m], frame drag
            (c_Dx, c_Dy, c_Dz) [kg/m] on the FRD airspeed, rotor radius R for the ground
            effect [m]); all 0 = ideal rotors.
        wind_ned_mps: constant (mean) wind in NED [m/s].
        dryden_enabled: add Dryden gusts (MIL-F-8785C, low altitude) to the mean wind.
        dryden_w20_mps: wind speed at 20 ft setting the gust intensity, sigma_w = 0.1 W20
            [m/s] (MIL-F-8785C: light 7.7, moderate 15.4, severe 23.2).
        dryden_altitude_m: altitude at which the gust scale lengths and intensities are
            evaluated [m] (held constant so the shaping filters are time-invariant; >= 3.048).
        position_noise_std_m, velocity_noise_std_mps, attitude_noise_std_rad,
        rates_noise_std_radps, accel_noise_std_mps2: white Gaussian noise (std, per axis) on
            the measured state; 0 = exact.
        rates_bias_std_radps: std of a constant gyro bias drawn at each reset [rad/s].
        estimate_error_time_constant_s: T > 0 makes the published position, velocity and
            attitude an estimator's output: Gauss-Markov errors correlated over T [s] with the
            position / attitude stds above, the velocity error the position error's rate
            (std position_noise_std_m / T; see :mod:`sim_vehicle.sensors`); 0 = white noise
            per sample.
        ekf_enabled: publish the output of the vehicle's navigation filter
            (:mod:`sim_vehicle.navigation`) run on simulated IMU and vision samples, instead of
            the true state plus the noise above (which is then unused).
        imu_gyro_noise_density_radpsrhz, imu_gyro_bias_walk_radps2rhz,
        imu_gyro_bias_time_constant_s, imu_gyro_turn_on_bias_radps: gyro white-noise density
            [rad/s/sqrt(Hz)], bias random walk [rad/s^2/sqrt(Hz)], bias correlation time [s],
            turn-on bias std [rad/s] (used when ekf_enabled).
        imu_accel_noise_density_mps2rhz, imu_accel_bias_walk_mps3rhz,
        imu_accel_bias_time_constant_s, imu_accel_turn_on_bias_mps2: the accelerometer's
            [m/s^2/sqrt(Hz)], [m/s^3/sqrt(Hz)], [s], [m/s^2].
        vision_rate_hz, vision_position_noise_std_m, vision_yaw_noise_std_rad: external
            position/yaw sensor (motion capture) rate [Hz] and white noise per sample [m], [rad].
        ekf2_evp_noise_m, ekf2_eva_noise_rad: the filter's floors on the vision position and
            yaw noise, PX4's EKF2_EVP_NOISE (default 0.1 m, minimum 0.01 m) and EKF2_EVA_NOISE
            (default 0.1 rad, minimum 0.05 rad) (``src/modules/ekf2/params_external_vision.yaml``).
        physics_rate_hz: physics (RK4) rate the vehicle steps at [Hz].
        seed: seed of the wind and sensor random streams (reproducible runs).
    """

    mass_kg: float = 0.625
    gravity_mps2: float = 9.8
    inertia_kgm2: Vec3 = (0.0019005, 0.0019536, 0.0036894)
    arm_length_m: float = 0.17
    rotor_thrust_coeff_nps2: float = 3.0e-6
    rotor_moment_coeff_nmps2: float = 4.8e-8
    rotor_speed_min_radps: float = 0.0
    rotor_speed_max_radps: float = 1100.0
    motor_time_constant_s: float = 0.0
    drag_coeff_nspm: float = 0.0
    rotor_drag_coeff_kgprad: float = 0.0
    rotor_inflow_coeff_kgprad: float = 0.0
    translational_lift_coeff_kgpm: float = 0.0
    parasitic_drag_coeff_kgpm: Vec3 = (0.0, 0.0, 0.0)
    ground_effect_rotor_radius_m: float = 0.0
    wind_ned_mps: Vec3 = (0.0, 0.0, 0.0)
    dryden_enabled: bool = False
    dryden_w20_mps: float = 0.0
    dryden_altitude_m: float = 10.0
    position_noise_std_m: float = 0.0
    velocity_noise_std_mps: float = 0.0
    attitude_noise_std_rad: float = 0.0
    rates_noise_std_radps: float = 0.0
    accel_noise_std_mps2: float = 0.0
    rates_bias_std_radps: float = 0.0
    estimate_error_time_constant_s: float = 0.0
    ekf_enabled: bool = False
    imu_gyro_noise_density_radpsrhz: float = 0.0
    imu_gyro_bias_walk_radps2rhz: float = 0.0
    imu_gyro_bias_time_constant_s: float = 1000.0
    imu_gyro_turn_on_bias_radps: float = 0.0
    imu_accel_noise_density_mps2rhz: float = 0.0
    imu_accel_bias_walk_mps3rhz: float = 0.0
    imu_accel_bias_time_constant_s: float = 300.0
    imu_accel_turn_on_bias_mps2: float = 0.0
    vision_rate_hz: float = 50.0
    vision_position_noise_std_m: float = 0.0
    vision_yaw_noise_std_rad: float = 0.0
    ekf2_evp_noise_m: float = 0.1
    ekf2_eva_noise_rad: float = 0.1
    physics_rate_hz: float = 1000.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in _VEC3_FIELDS:
            value = getattr(self, name)
            try:
                a, b, c = value
                vec = (float(a), float(b), float(c))
            except (TypeError, ValueError) as exc:
                raise ConfigError(f"{name} must be three numbers, got {value!r}") from exc
            if isinstance(a, bool) or isinstance(b, bool) or isinstance(c, bool):
                raise ConfigError(f"{name} must be three numbers, got {value!r}")
            if not all(math.isfinite(v) for v in vec):
                raise ConfigError(f"{name} must be finite, got {value!r}")
            object.__setattr__(self, name, vec)
        for f in fields(self):
            if f.name in _VEC3_FIELDS:
                continue
            value = getattr(self, f.name)
            if f.name in ("dryden_enabled", "ekf_enabled"):
                if not isinstance(value, bool):
                    raise ConfigError(f"{f.name} must be true or false, got {value!r}")
                continue
            if f.name == "seed":
                if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                    raise ConfigError(f"seed must be a non-negative integer, got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ConfigError(f"{f.name} must be a finite number, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        positive = ("mass_kg", "gravity_mps2", "arm_length_m", "rotor_thrust_coeff_nps2",
                    "rotor_moment_coeff_nmps2", "rotor_speed_max_radps", "physics_rate_hz",
                    "imu_gyro_bias_time_constant_s", "imu_accel_bias_time_constant_s", "vision_rate_hz")
        for name in positive:
            if getattr(self, name) <= 0.0:
                raise ConfigError(f"{name} must be > 0, got {getattr(self, name)}")
        if any(j <= 0.0 for j in self.inertia_kgm2):
            raise ConfigError(f"inertia_kgm2 must be three positive numbers, got {self.inertia_kgm2}")
        jx, jy, jz = self.inertia_kgm2
        if jx + jy < jz or jy + jz < jx or jz + jx < jy:
            raise ConfigError(f"inertia_kgm2 {self.inertia_kgm2} violates the triangle inequality")
        if math.hypot(*self.wind_ned_mps) > _MAX_WIND_MPS:
            raise ConfigError(
                f"wind_ned_mps must be at most {_MAX_WIND_MPS:g} m/s in magnitude, got {self.wind_ned_mps}"
            )
        if self.dryden_w20_mps > _MAX_WIND_MPS:
            raise ConfigError(
                f"dryden_w20_mps must be at most {_MAX_WIND_MPS:g} m/s, got {self.dryden_w20_mps}"
            )
        if any(c < 0.0 for c in self.parasitic_drag_coeff_kgpm):
            raise ConfigError(f"parasitic_drag_coeff_kgpm must be >= 0, got {self.parasitic_drag_coeff_kgpm}")
        non_negative = ("rotor_speed_min_radps", "motor_time_constant_s", "drag_coeff_nspm",
                        "rotor_drag_coeff_kgprad", "rotor_inflow_coeff_kgprad",
                        "translational_lift_coeff_kgpm", "ground_effect_rotor_radius_m",
                        "dryden_w20_mps", "position_noise_std_m", "velocity_noise_std_mps",
                        "attitude_noise_std_rad", "rates_noise_std_radps", "accel_noise_std_mps2",
                        "rates_bias_std_radps", "estimate_error_time_constant_s",
                        "imu_gyro_noise_density_radpsrhz", "imu_gyro_bias_walk_radps2rhz",
                        "imu_gyro_turn_on_bias_radps", "imu_accel_noise_density_mps2rhz",
                        "imu_accel_bias_walk_mps3rhz", "imu_accel_turn_on_bias_mps2",
                        "vision_position_noise_std_m", "vision_yaw_noise_std_rad")
        for name in non_negative:
            if getattr(self, name) < 0.0:
                raise ConfigError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.rotor_speed_min_radps >= self.rotor_speed_max_radps:
            raise ConfigError(
                f"rotor_speed_min_radps ({self.rotor_speed_min_radps}) must be below "
                f"rotor_speed_max_radps ({self.rotor_speed_max_radps})"
            )
        if self.ekf2_evp_noise_m < 0.01 or self.ekf2_eva_noise_rad < 0.05:
            raise ConfigError(
                "ekf2_evp_noise_m must be >= 0.01 m and ekf2_eva_noise_rad >= 0.05 rad (PX4's minimums), "
                f"got "
                f"{self.ekf2_evp_noise_m} and {self.ekf2_eva_noise_rad}"
            )
        if self.dryden_altitude_m < 3.048:
            raise ConfigError(f"dryden_altitude_m must be >= 3.048 m (10 ft), got {self.dryden_altitude_m}")
        if self.dryden_enabled and self.dryden_w20_mps <= 0.0:
            raise ConfigError("dryden_enabled needs dryden_w20_mps > 0")
        if self.max_thrust_n <= self.weight_n:
            raise ConfigError(
                f"max thrust 4 k_f w_max^2 = {self.max_thrust_n:.4g} N cannot lift the weight "
                f"{self.weight_n:.4g} N: raise rotor_thrust_coeff_nps2 or rotor_speed_max_radps"
            )
        if self.min_thrust_n >= self.weight_n:
            raise ConfigError(
                f"min thrust 4 k_f w_min^2 = {self.min_thrust_n:.4g} N is not below the weight "
                f"{self.weight_n:.4g} N: the vehicle could never land"
            )

    # --- derived -------------------------------------------------------------------

    @property
    def weight_n(self) -> float:
        """m g [N]."""
        return self.mass_kg * self.gravity_mps2

    @property
    def rotor_thrust_max_n(self) -> float:
        """Thrust of one rotor at its maximum speed, k_f w_max^2 [N]."""
        return self.rotor_thrust_coeff_nps2 * self.rotor_speed_max_radps ** 2

    @property
    def rotor_thrust_min_n(self) -> float:
        """Thrust of one rotor at its minimum speed, k_f w_min^2 [N]."""
        return self.rotor_thrust_coeff_nps2 * self.rotor_speed_min_radps ** 2

    @property
    def max_thrust_n(self) -> float:
        """Collective thrust at throttle 1.0, 4 k_f w_max^2 [N]."""
        return 4.0 * self.rotor_thrust_max_n

    @property
    def min_thrust_n(self) -> float:
        """Collective thrust with every rotor at its minimum speed, 4 k_f w_min^2 [N]."""
        return 4.0 * self.rotor_thrust_min_n

    @property
    def hover_throttle(self) -> float:
        """Throttle holding the weight, m g / max_thrust_n (PX4 MPC_THR_HOVER)."""
        return self.weight_n / self.max_thrust_n

    @property
    def yaw_moment_ratio_m(self) -> float:
        """k_m / k_f [m]: yaw moment per newton of rotor thrust."""
        return self.rotor_moment_coeff_nmps2 / self.rotor_thrust_coeff_nps2

    @property
    def max_torque_nm(self) -> Vec3:
        """Torque at normalized 1.0 about FRD x, y, z [N m] (see the module docstring)."""
        f_hover = 0.25 * self.weight_n
        margin = min(self.rotor_thrust_max_n - f_hover, f_hover - self.rotor_thrust_min_n)
        a = self.arm_length_m / math.sqrt(2.0)
        return (4.0 * a * margin, 4.0 * a * margin, 4.0 * self.yaw_moment_ratio_m * margin)

    def rotor_geometry(self) -> QuadXGeometry:
        """The Quad-X geometry and rotor coefficients, for :mod:`ucfas_mav.core.aerodynamics`."""
        return QuadXGeometry(self.arm_length_m, self.rotor_thrust_coeff_nps2, self.rotor_moment_coeff_nmps2)

    def aero_coefficients(self) -> AeroCoefficients:
        """The aerodynamic coefficients (all zero: ideal rotors)."""
        return AeroCoefficients.of(self)

    @property
    def physics_dt_s(self) -> float:
        """Physics step 1 / physics_rate_hz [s]."""
        return 1.0 / self.physics_rate_hz

    # --- construction / persistence ----------------------------------------------------

    def with_(self, **changes: object) -> VehicleConfig:
        """A copy with some fields replaced (validated again)."""
        try:
            return replace(self, **changes)
        except TypeError as exc:
            raise ConfigError(f"unknown vehicle config field: {exc}") from exc

    def to_dict(self) -> dict[str, object]:
        """Plain data (lists for vectors), as written to TOML and to log metadata."""
        d = asdict(self)
        for name in _VEC3_FIELDS:
            d[name] = list(getattr(self, name))
        return d

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> VehicleConfig:
        """Build from a mapping; unknown keys are a :class:`ConfigError`, missing keys default."""
        if not isinstance(data, dict):
            raise ConfigError(f"vehicle config must be a table, got {type(data).__name__}")
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ConfigError(f"unknown vehicle config key(s): {', '.join(sorted(unknown))}")
        return cls(**data)  # type: ignore[arg-type]

    def save_toml(self, path: str | Path) -> None:
        """Write the configuration as TOML (every field, so the file is self-contained)."""
        Path(path).write_text(tomli_w.dumps(self.to_dict()))

    @classmethod
    def load_toml(cls, path: str | Path) -> VehicleConfig:
        """Read a configuration from TOML (top level or a ``[vehicle]`` table)."""
        p = Path(path)
        data = read_toml(p, ConfigError, "vehicle config file", table="vehicle")
        try:
            return cls.from_dict(data)
        except ConfigError as exc:
            raise ConfigError(f"{p}: {exc}") from exc

    @classmethod
    def profile(cls, name: str) -> VehicleConfig:
        """A shipped profile by name (``default``, ``realistic``) or a path to a TOML file."""
        candidate = PROFILES_DIR / f"{name}.toml"
        if candidate.is_file():
            return cls.load_toml(candidate)
        p = Path(name)
        if p.suffix == ".toml" or p.exists():
            return cls.load_toml(p)
        raise ConfigError(f"unknown vehicle profile {name!r} (shipped: {', '.join(profile_names())})")


def profile_names() -> tuple[str, ...]:
    """Names of the shipped profiles in ``sim_vehicle/profiles``."""
    return tuple(sorted(p.stem for p in PROFILES_DIR.glob("*.toml")))
