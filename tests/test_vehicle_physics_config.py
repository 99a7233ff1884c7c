"""VehicleConfig: defaults, derived limits, TOML round trip, shipped profiles, validation."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from sim_vehicle.config import ConfigError, VehicleConfig, profile_names
from sim_vehicle.rotors import SAT_ROLL_PITCH, SAT_YAW, QuadXRotors


def test_default_is_the_papers_ideal_vehicle() -> None:
    c = VehicleConfig()
    assert c.mass_kg == 0.625
    assert c.gravity_mps2 == 9.8
    assert c.inertia_kgm2 == (0.0019005, 0.0019536, 0.0036894)
    assert c.motor_time_constant_s == 0.0
    assert c.drag_coeff_nspm == 0.0
    assert c.wind_ned_mps == (0.0, 0.0, 0.0) and not c.dryden_enabled
    assert all(getattr(c, n) == 0.0 for n in ("position_noise_std_m", "velocity_noise_std_mps",
                                              "attitude_noise_std_rad", "rates_noise_std_radps"))
    assert VehicleConfig.profile("default") == c


def test_derived_quantities() -> None:
    c = VehicleConfig()
    kf, wmax = c.rotor_thrust_coeff_nps2, c.rotor_speed_max_radps
    assert c.max_thrust_n == pytest.approx(4 * kf * wmax**2, rel=1e-15)
    assert 2.0 < c.max_thrust_n / c.weight_n < 2.5
    assert c.hover_throttle == pytest.approx(c.weight_n / c.max_thrust_n, rel=1e-15)
    tx, ty, tz = c.max_torque_nm
    assert tx == ty and tx >= 0.5  # the paper's torque limit is available on roll and pitch
    assert tz > 0.05


@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("profile", ["default", "realistic"])
def test_max_torque_is_exactly_deliverable_at_hover(axis: int, profile: str) -> None:
    """Torque at normalized 1.0 alone at hover thrust: unsaturated; 1 % more: saturated."""
    c = VehicleConfig.profile(profile)
    r = QuadXRotors(c)
    for sign in (1.0, -1.0):
        tau = [0.0, 0.0, 0.0]
        tau[axis] = sign * c.max_torque_nm[axis] * (1.0 - 1e-12)
        f = r.allocate(c.weight_n, *tau)
        assert r.last_saturation == 0
        w = r.wrench(f)
        assert w[0] == pytest.approx(c.weight_n, rel=1e-12)
        assert w[1 + axis] == pytest.approx(tau[axis], rel=1e-9)
        tau[axis] = sign * c.max_torque_nm[axis] * 1.01
        r.allocate(c.weight_n, *tau)
        assert r.last_saturation & (SAT_YAW if axis == 2 else SAT_ROLL_PITCH)


def test_toml_round_trip(tmp_path: Path) -> None:
    c = VehicleConfig().with_(mass_kg=0.8, wind_ned_mps=(1.0, -2.0, 0.5), dryden_enabled=True,
                              dryden_w20_mps=3.0, seed=42, motor_time_constant_s=0.02)
    path = tmp_path / "v.toml"
    c.save_toml(path)
    assert VehicleConfig.load_toml(path) == c
    # A partial file keeps the defaults for missing keys, under a [vehicle] table too.
    path.write_text("[vehicle]\nmass_kg = 0.7\n")
    assert VehicleConfig.load_toml(path) == VehicleConfig().with_(mass_kg=0.7)


def test_shipped_profiles() -> None:
    assert {"default", "realistic"} <= set(profile_names())
    r = VehicleConfig.profile("realistic")
    assert 0.02 <= r.motor_time_constant_s <= 0.03
    assert r.dryden_enabled and any(r.wind_ned_mps)
    assert not r.aero_coefficients().is_ideal and r.rotor_drag_coeff_kgprad > 0
    assert VehicleConfig.profile("default").aero_coefficients().is_ideal
    assert r.position_noise_std_m > 0 and r.rates_noise_std_radps > 0
    assert r.mass_kg == 0.625 and r.inertia_kgm2 == VehicleConfig().inertia_kgm2


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"mass_kg": -1.0}, "mass_kg must be > 0"),
        ({"mass_kg": math.nan}, "mass_kg must be a finite number"),
        ({"inertia_kgm2": (1.0, 2.0)}, "inertia_kgm2 must be three numbers"),
        ({"inertia_kgm2": (0.001, 0.001, 0.01)}, "triangle inequality"),
        ({"rotor_speed_max_radps": 500.0}, "cannot lift the weight"),
        ({"rotor_speed_min_radps": 1200.0}, "must be below"),
        ({"motor_time_constant_s": -0.1}, "motor_time_constant_s must be >= 0"),
        ({"dryden_enabled": True}, "dryden_w20_mps > 0"),
        ({"dryden_enabled": 1}, "true or false"),
        ({"seed": -3}, "seed must be a non-negative integer"),
        ({"wind_ned_mps": (0.0, math.inf, 0.0)}, "wind_ned_mps must be finite"),
        ({"mass_kg": "heavy"}, "mass_kg must be a finite number"),
    ],
)
def test_validation_errors_are_clear(changes: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        VehicleConfig().with_(**changes)


def test_file_errors_are_clear(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such vehicle config file"):
        VehicleConfig.load_toml(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("mass_kg = = 1\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        VehicleConfig.load_toml(bad)
    bad.write_text("mass_kg = 0.6\nmass = 1\n")
    with pytest.raises(ConfigError, match=r"unknown vehicle config key.*mass"):
        VehicleConfig.load_toml(bad)
    bad.write_text("mass_kg = -0.6\n")
    with pytest.raises(ConfigError, match=r"bad\.toml: mass_kg must be > 0"):
        VehicleConfig.load_toml(bad)
    with pytest.raises(ConfigError, match="unknown vehicle profile"):
        VehicleConfig.profile("nonexistent")
    with pytest.raises(ConfigError, match="unknown vehicle config field"):
        VehicleConfig().with_(mass=1.0)
