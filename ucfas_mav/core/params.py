"""Vehicle parameters the controller needs: mass, gravity, inertia, actuator limits.

The paper's simulation set-up is the named preset :meth:`VehicleParams.paper`.
Parameters load from and save to TOML::

    mass_kg = 0.625
    gravity_mps2 = 9.8
    inertia_kgm2 = [0.0019005, 0.0019536, 0.0036894]
    thrust_min_n = -100.0
    thrust_max_n = 100.0
    torque_max_nm = [0.5, 0.5, 0.5]
    # optional actuator knowledge for the controller's compensation (0 or absent: none)
    motor_time_constant_s = 0.03
    command_latency_s = 0.008
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import tomli_w

from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.toml_file import read_toml
from ucfas_mav.core.types import Vec3, vec3

#: Fields that may be absent (default 0: no compensation).
_OPTIONAL = ("motor_time_constant_s", "command_latency_s", "arm_length_m", "yaw_moment_ratio_m")


class ParamsError(UcfasError, ValueError):
    """Raised for vehicle parameters that are missing, malformed or non-physical."""


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Rigid-body and actuator parameters of a quadrotor.

    Attributes:
        mass_kg: total mass [kg].
        gravity_mps2: gravitational acceleration [m/s^2], positive.
        inertia_kgm2: principal moments of inertia (Jx, Jy, Jz) about FRD axes [kg m^2].
        thrust_min_n, thrust_max_n: collective thrust limits [N]. The paper allows
            negative thrust (-100 N); a real vehicle's minimum is >= 0.
        torque_max_nm: symmetric torque limits about FRD x, y, z [N m].
        motor_time_constant_s: known first-order lag from commanded to produced thrust and
            torque [s]; > 0 makes UC-FAS lead it (``T + tau_m T'``). 0: none (default).
        command_latency_s: known transport delay from the controller's command to its
            effect [s]; > 0 makes UC-FAS predict the state that far ahead. 0: none (default).
        arm_length_m: Quad-X centre of mass to each rotor axis [m]; yaw_moment_ratio_m: a
            rotor's yaw moment per newton of its thrust, k_m / k_f [m]. Only the rates-thrust
            conversion for ArduCopter uses them (its parameters give no torque of a unit
            rate-loop output); 0: unknown (default).

    The optional fields (actuator, geometry) are written (to TOML, logs) only when non-zero, so
    parameter files and logs without them read as before.
    """

    mass_kg: float
    gravity_mps2: float
    inertia_kgm2: Vec3
    thrust_min_n: float
    thrust_max_n: float
    torque_max_nm: Vec3
    motor_time_constant_s: float = 0.0
    command_latency_s: float = 0.0
    arm_length_m: float = 0.0
    yaw_moment_ratio_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("inertia_kgm2", "torque_max_nm"):
            value = getattr(self, name)
            try:
                vec = vec3(value)
            except (TypeError, ValueError):
                raise ParamsError(f"{name} must be three numbers, got {value!r}") from None
            if any(isinstance(v, bool) for v in value):
                raise ParamsError(f"{name} must be three numbers, got {value!r}")
            object.__setattr__(self, name, vec)
        for name in ("mass_kg", "gravity_mps2", "thrust_min_n", "thrust_max_n"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ParamsError(f"{name} must be a finite number, got {value!r}")
            object.__setattr__(self, name, float(value))
        for name in ("motor_time_constant_s", "command_latency_s"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 1.0:
                raise ParamsError(f"{name} must be a number in [0, 1] s, got {value!r}")
            object.__setattr__(self, name, float(value))
        for name in ("arm_length_m", "yaw_moment_ratio_m"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= 100.0:
                raise ParamsError(f"{name} must be a number in [0, 100] m, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.mass_kg <= 0:
            raise ParamsError(f"mass_kg must be > 0, got {self.mass_kg}")
        if self.gravity_mps2 <= 0:
            raise ParamsError(f"gravity_mps2 must be > 0, got {self.gravity_mps2}")
        if any(not math.isfinite(j) or j <= 0 for j in self.inertia_kgm2):
            raise ParamsError(f"inertia_kgm2 must be three positive numbers, got {self.inertia_kgm2}")
        jx, jy, jz = self.inertia_kgm2
        if jx + jy < jz or jy + jz < jx or jz + jx < jy:
            raise ParamsError(
                f"inertia_kgm2 {self.inertia_kgm2} violates the triangle inequality "
                "(each principal moment must not exceed the sum of the other two)"
            )
        if any(not math.isfinite(t) or t <= 0 for t in self.torque_max_nm):
            raise ParamsError(f"torque_max_nm must be three positive numbers, got {self.torque_max_nm}")
        if not self.thrust_max_n > self.thrust_min_n:
            raise ParamsError(
                f"thrust_max_n ({self.thrust_max_n}) must exceed thrust_min_n ({self.thrust_min_n})"
            )
        if self.thrust_max_n <= self.mass_kg * self.gravity_mps2:
            raise ParamsError(
                f"thrust_max_n ({self.thrust_max_n} N) cannot lift the vehicle's weight "
                f"({self.mass_kg * self.gravity_mps2:.3f} N)"
            )

    @classmethod
    def paper(cls) -> VehicleParams:
        """The seed paper's simulation set-up (m = 0.625 kg, T in [-100, 100] N, |tau| <= 0.5 N m)."""
        return cls(
            mass_kg=0.625,
            gravity_mps2=9.8,
            inertia_kgm2=(0.0019005, 0.0019536, 0.0036894),
            thrust_min_n=-100.0,
            thrust_max_n=100.0,
            torque_max_nm=(0.5, 0.5, 0.5),
        )

    @property
    def weight_n(self) -> float:
        """m g [N]."""
        return self.mass_kg * self.gravity_mps2

    def with_(self, **changes: object) -> VehicleParams:
        """A copy with some fields replaced (validated again)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, object]:
        """Plain-data form (lists for vectors), as written to TOML and to log metadata."""
        d = asdict(self)
        d["inertia_kgm2"] = list(self.inertia_kgm2)
        d["torque_max_nm"] = list(self.torque_max_nm)
        for name in _OPTIONAL:
            if d[name] == 0.0:
                del d[name]
        return d

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> VehicleParams:
        """Build from a plain mapping; unknown or missing keys are a :class:`ParamsError`."""
        known = {f for f in cls.__dataclass_fields__}
        unknown = set(data) - known
        if unknown:
            raise ParamsError(f"unknown vehicle parameter(s): {', '.join(sorted(unknown))}")
        missing = known - set(data) - set(_OPTIONAL)
        if missing:
            raise ParamsError(f"missing vehicle parameter(s): {', '.join(sorted(missing))}")
        try:
            return cls(**data)  # type: ignore[arg-type]
        except (TypeError, ValueError) as exc:
            if isinstance(exc, ParamsError):
                raise
            raise ParamsError(f"malformed vehicle parameters: {exc}") from exc

    def save_toml(self, path: str | Path) -> None:
        """Write the parameters as a TOML file."""
        Path(path).write_text(tomli_w.dumps(self.to_dict()))

    @classmethod
    def load_toml(cls, path: str | Path) -> VehicleParams:
        """Read parameters from a TOML file (top level, or a ``[vehicle]`` table)."""
        return cls.from_dict(read_toml(path, ParamsError, "parameter file", table="vehicle"))
