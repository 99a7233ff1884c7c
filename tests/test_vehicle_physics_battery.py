"""The bundled vehicle's battery model on its own: the load equation, charge bookkeeping, rotor power."""

from __future__ import annotations

import math

import pytest

from sim_vehicle.battery import AIR_DENSITY_KGPM3, Battery, BatteryConfig, rotor_power_w
from sim_vehicle.config import VehicleConfig


def test_load_solves_ohms_law_with_the_power_drawn() -> None:
    b = Battery()
    for p in (0.0, 5.0, 86.0, 300.0, 1000.0):
        v, i = b.load(p)
        assert v == pytest.approx(b.open_circuit_v - i * b.config.internal_resistance_ohm, abs=1e-12)
        assert v * i == pytest.approx(p, rel=1e-12, abs=1e-12)
    # Past the pack's maximum power OCV^2 / 4R the voltage collapses to OCV / 2, never NaN.
    ocv, r = b.open_circuit_v, b.config.internal_resistance_ohm
    v, i = b.load(2.0 * ocv * ocv / (4.0 * r))
    assert v == pytest.approx(ocv / 2) and i == pytest.approx(ocv / (2 * r))
    assert b.load(math.nan) == (ocv, 0.0)


def test_charge_is_the_integral_of_current_and_voltage_follows_soc() -> None:
    cfg = BatteryConfig(cells=3, capacity_ah=1.5)
    b = Battery(cfg)
    assert b.open_circuit_v == pytest.approx(3 * 4.05) and b.remaining == 1.0
    v0, i0 = b.load(100.0)
    dt, n = 0.01, 36_000  # 6 minutes at ~8.3 A
    charge = 0.0
    for _ in range(n):
        _, i = b.load(100.0)
        charge += i * dt / 3600.0
        b.step(dt, 100.0)
    assert b.consumed_ah == pytest.approx(charge, rel=1e-12)
    assert b.remaining == pytest.approx(1.0 - charge / 1.5, rel=1e-12)
    assert b.current_a > i0 and b.voltage_v < v0  # lower OCV: more current for the same power
    assert b.open_circuit_v == pytest.approx(3 * (3.5 + b.remaining * 0.55))
    b.step(-1.0, 100.0)
    b.step(math.nan, 100.0)
    assert b.consumed_ah == pytest.approx(charge, rel=1e-12)  # bad dt: nothing changes


def test_rotor_power_is_momentum_theory_over_efficiency() -> None:
    cfg = BatteryConfig()
    t = VehicleConfig().weight_n / 4.0
    area = math.pi * 0.0635**2
    ideal = t**1.5 / math.sqrt(2.0 * AIR_DENSITY_KGPM3 * area)
    assert rotor_power_w(cfg, (t, t, t, t)) == pytest.approx(4.0 * ideal / 0.5, rel=1e-12)
    assert rotor_power_w(cfg, (0.0, -1.0, 0.0, 0.0)) == 0.0
    # Hover on the default vehicle: ~86 W, ~7.6 A, ~12 minutes from full.
    p = rotor_power_w(cfg, (t,) * 4) + cfg.avionics_power_w
    v, i = Battery(cfg).load(p)
    assert 80.0 < p < 95.0 and 7.0 < i < 8.5 and 11.8 < v < 12.0
    assert 10.0 < 1.5 / i * 60.0 < 13.0
    # The vehicle's per-period call is the same power.
    b1, b2 = Battery(cfg), Battery(cfg)
    kf = VehicleConfig().rotor_thrust_coeff_nps2
    speeds = (700.0, 710.0, 690.0, 705.0)
    b1.step_rotors(0.004, speeds, kf)
    b2.step(0.004, rotor_power_w(cfg, tuple(kf * w * w for w in speeds)) + cfg.avionics_power_w)
    got = (b1.voltage_v, b1.current_a, b1.consumed_ah)
    assert got == pytest.approx((b2.voltage_v, b2.current_a, b2.consumed_ah), rel=1e-12)


def test_bad_configs_are_clear_errors() -> None:
    with pytest.raises(ValueError, match="cells"):
        BatteryConfig(cells=0)
    with pytest.raises(ValueError, match="v_empty"):
        BatteryConfig(v_empty_cell_v=4.2)
    with pytest.raises(ValueError, match="propulsion_efficiency"):
        BatteryConfig(propulsion_efficiency=1.5)
    with pytest.raises(ValueError, match="internal_resistance"):
        BatteryConfig(internal_resistance_ohm=-0.1)
