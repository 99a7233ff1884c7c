"""Each scenario knob of the benchmark has the effect it is meant to have (UC-FAS on the spiral)."""

from __future__ import annotations

import math

import pytest

from ucfas_mav.bench import BenchCase, noise_scenario_fields, run_case
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.simulation import Scenario

PARAMS = VehicleParams.paper()
DURATION_S, SETTLE_S = 12.0, 6.0


def _run(controller: str, scenario: Scenario, reference: str = "spiral"):
    r = run_case(BenchCase(controller, reference, PARAMS, scenario, duration_s=DURATION_S, settle_s=SETTLE_S))
    assert r.status == "ok", r.error or r.divergence_reason
    return r.metrics


@pytest.fixture(scope="module")
def ideal():
    return _run("ucfas", Scenario())


def test_mass_mismatch_leaves_the_predicted_steady_z_error_and_integral_action_removes_it(ideal) -> None:
    heavy = Scenario(mass_scale=1.1)
    m = _run("ucfas", heavy)
    # z loop e'' + 9 e' + 20 e = 0 with thrust short by the mass ratio s: steady sag g (s - 1) / 20.
    expected = PARAMS.gravity_mps2 * 0.1 / 20.0
    assert m.axis_rms_m[2] == pytest.approx(expected, rel=0.01)
    assert m.axis_max_m[2] == pytest.approx(expected, rel=0.01)
    assert ideal.axis_rms_m[2] < 1e-9
    mi = _run("ucfas-integral", heavy)
    assert mi.axis_rms_m[2] < 1e-6
    assert mi.position_rms_m < 0.01 * m.position_rms_m


def test_inertia_mismatch_increases_error(ideal) -> None:
    m = _run("ucfas", Scenario(inertia_scale=1.3))
    assert m.position_rms_m > 10.0 * ideal.position_rms_m
    assert m.yaw_rms_rad > 10.0 * ideal.yaw_rms_rad


def test_wind_and_gusts_increase_error(ideal) -> None:
    wind = _run("ucfas", Scenario(wind_ned_mps=(2.0, 0.0, 0.0), drag_nspm=0.1))
    assert wind.position_rms_m > 1e4 * ideal.position_rms_m
    # 2 m/s through 0.1 N s/m drag is a 0.2 N push (plus drag of the vehicle's own motion),
    # unmodelled by UC-FAS: an error in the cm range, not a departure.
    assert wind.position_rms_m < 0.2
    gust = _run("ucfas", Scenario(gust_std_mps=1.0, drag_nspm=0.1, seed=3))
    assert gust.position_rms_m > 1e4 * ideal.position_rms_m


def test_sensor_noise_increases_error_with_level(ideal) -> None:
    low = _run("ucfas", Scenario(**noise_scenario_fields(0.5)))
    high = _run("ucfas", Scenario(**noise_scenario_fields(2.0)))
    assert low.position_rms_m > 1e3 * ideal.position_rms_m
    assert high.position_rms_m > 2.0 * low.position_rms_m
    assert noise_scenario_fields(0.0) == {
        "position_noise_std_m": 0.0,
        "velocity_noise_std_mps": 0.0,
        "euler_noise_std_rad": 0.0,
        "rates_noise_std_radps": 0.0,
    }
    with pytest.raises(ValueError):
        noise_scenario_fields(-1.0)
    with pytest.raises(ValueError):
        noise_scenario_fields(math.nan)


def test_latency_increases_error_and_enough_of_it_diverges(ideal) -> None:
    one = _run("ucfas", Scenario(latency_steps=1))
    three = _run("ucfas", Scenario(latency_steps=3))
    assert one.position_rms_m > 2.0 * ideal.position_rms_m
    assert three.position_rms_m > 2.0 * one.position_rms_m
    r = run_case(BenchCase("ucfas", "spiral", PARAMS, Scenario(latency_steps=20), duration_s=DURATION_S))
    assert r.diverged and r.status == "diverged" and r.divergence_time_s is not None


def test_motor_lag_increases_error(ideal) -> None:
    m = _run("ucfas", Scenario(motor_time_constant_s=0.02))
    assert m.position_rms_m > 5.0 * ideal.position_rms_m
    assert m.yaw_rms_rad > 5.0 * ideal.yaw_rms_rad


def test_thrust_scale_sags_like_the_equivalent_mass_mismatch() -> None:
    m = _run("ucfas", Scenario(thrust_scale=0.9))
    # Produced thrust 0.9 x commanded: steady g (1 / 0.9 - 1) / 20 below the reference.
    assert m.axis_rms_m[2] == pytest.approx(PARAMS.gravity_mps2 * (1.0 / 0.9 - 1.0) / 20.0, rel=0.01)
