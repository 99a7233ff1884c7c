"""``ucfas-mav bench --mavlink``: the same benchmark flown against the bundled vehicle over UDP."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from support.cli import run_bench

from ucfas_mav.bench import (
    CONTROLLER_NAMES,
    BenchError,
    build_cases,
    check_mavlink_scenario,
    mavlink_link_args,
    mavlink_vehicle_config,
)
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.simulation import Scenario

PARAMS = VehicleParams.paper()


def test_scenario_maps_onto_the_bundled_vehicle_config() -> None:
    sc = Scenario(
        mass_scale=1.1,
        inertia_scale=(1.2, 1.3, 1.1),
        thrust_scale=0.9,
        wind_ned_mps=(1.0, 2.0, 0.0),
        gust_std_mps=0.5,
        drag_nspm=0.1,
        position_noise_std_m=0.01,
        euler_noise_std_rad=0.002,
        motor_time_constant_s=0.03,
        seed=7,
    )
    cfg, nominal = mavlink_vehicle_config(PARAMS, sc)
    assert nominal.mass_kg == PARAMS.mass_kg and nominal.inertia_kgm2 == PARAMS.inertia_kgm2
    assert cfg.mass_kg == pytest.approx(1.1 * PARAMS.mass_kg)
    assert cfg.inertia_kgm2 == pytest.approx(
        tuple(s * j for s, j in zip((1.2, 1.3, 1.1), PARAMS.inertia_kgm2))
    )
    assert cfg.max_thrust_n == pytest.approx(0.9 * nominal.max_thrust_n)
    assert cfg.wind_ned_mps == (1.0, 2.0, 0.0) and cfg.drag_coeff_nspm == 0.1
    assert cfg.dryden_enabled and cfg.dryden_w20_mps == pytest.approx(5.0)
    assert cfg.position_noise_std_m == 0.01 and cfg.attitude_noise_std_rad == 0.002
    assert cfg.motor_time_constant_s == 0.03 and cfg.seed == 7
    ideal, _ = mavlink_vehicle_config(PARAMS, Scenario())
    assert ideal == nominal


def test_knobs_the_vehicle_cannot_reproduce_are_refused() -> None:
    for sc in (
        Scenario(torque_scale=0.9),
        Scenario(initial_position_error_ned_m=(1.0, 0.0, 0.0)),
    ):
        with pytest.raises(BenchError, match="not available over MAVLink"):
            check_mavlink_scenario(sc)
    with pytest.raises(BenchError, match="large-error"):
        build_cases(["ucfas"], ["large-error"], PARAMS, Scenario(), transport="mavlink")
    with pytest.raises(BenchError, match="1000 Hz"):
        build_cases(["ucfas"], ["spiral"], PARAMS, Scenario(), rate_hz=2000.0, transport="mavlink")
    with pytest.raises(BenchError, match="transport"):
        build_cases(["ucfas"], ["spiral"], PARAMS, Scenario(), transport="carrier-pigeon")


def test_command_delay_is_the_vehicle_links_uplink_latency() -> None:
    assert mavlink_link_args(Scenario(), 250.0) == ()
    assert mavlink_link_args(Scenario(latency_steps=20), 250.0) == ("--link-latency-ms", "0,80.0")
    # Whole lockstep periods (round(1e6 / rate) us each), as the vehicle steps them.
    assert mavlink_link_args(Scenario(latency_steps=3), 300.0) == ("--link-latency-ms", "0,9.999")
    check_mavlink_scenario(Scenario(latency_steps=20))


@pytest.mark.slow
def test_bench_over_mavlink_delays_the_setpoints_and_compensates_the_delay(tmp_path: Path) -> None:
    """--latency-steps 20 over MAVLink: 80 ms on the vehicle's link; the -comp row, told it, flies."""
    p = run_bench("--mavlink", "--latency-steps", "20", "--controllers", "ucfas-comp", "--references",
                  "spiral", "--duration", "6", "--settle", "3", "--json", cwd=tmp_path, timeout_s=180.0)
    assert p.returncode == 0, p.stderr
    (run,) = json.loads(p.stdout)["results"]
    assert run["status"] == "ok", run
    m = run["metrics"]
    assert m["samples"] == pytest.approx(750, abs=2)
    assert m["true_position_rms_m"] < 1e-4, m


@pytest.mark.slow
def test_bench_over_mavlink_flies_the_bundled_vehicle(tmp_path: Path) -> None:
    p = run_bench(
        "--mavlink",
        "--controllers",
        "ucfas,cascade",
        "--references",
        "spiral",
        "--duration",
        "6",
        "--settle",
        "3",
        "--mass-scale",
        "1.1",
        "--jobs",
        "2",
        "--json",
        cwd=tmp_path,
        timeout_s=180.0,
    )
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["setup"]["transport"] == "mavlink"
    runs = {r["controller"]: r for r in doc["results"]}
    assert all(r["status"] == "ok" and r["transport"] == "mavlink" for r in runs.values())
    # Over the link, plain UC-FAS on a vehicle 10 % heavier than modelled sags g * 0.1 / 20.
    assert runs["ucfas"]["metrics"]["axis_rms_m"][2] == pytest.approx(9.8 * 0.1 / 20.0, rel=0.02)
    # The cascade's velocity integrator removes most of it.
    assert runs["cascade"]["metrics"]["axis_rms_m"][2] < 0.01
    assert runs["ucfas"]["metrics"]["samples"] == pytest.approx(750, abs=2)


def test_output_mode_is_checked_and_carried() -> None:
    with pytest.raises(BenchError, match="output mode"):
        build_cases(["ucfas"], ["spiral"], PARAMS, Scenario(), output_mode="torque-please")
    with pytest.raises(BenchError, match="--mavlink"):
        build_cases(["ucfas"], ["spiral"], PARAMS, Scenario(), output_mode="rates-thrust")
    (case,) = build_cases(["ucfas"], ["spiral"], PARAMS, Scenario(), transport="mavlink",
                          output_mode="rates-thrust")
    assert case.output_mode == "rates-thrust"


@pytest.mark.slow
def test_bench_rates_thrust_flies_every_controller_through_the_px4_rate_loop(tmp_path: Path) -> None:
    p = run_bench("--mavlink", "--output-mode", "rates-thrust", "--references", "spiral", "--duration", "4",
               "--settle", "2", "--jobs", "2", "--json", cwd=tmp_path, timeout_s=300.0)
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert doc["setup"]["output_mode"] == "rates-thrust"
    runs = {r["controller"]: r for r in doc["results"]}
    assert set(runs) == set(CONTROLLER_NAMES)
    assert all(r["status"] == "ok" for r in runs.values()), runs
    # Through PX4's default-gain rate loop: UC-FAS well under a millimetre (measured 0.06 mm).
    assert runs["ucfas"]["metrics"]["position_rms_m"] < 1e-3
