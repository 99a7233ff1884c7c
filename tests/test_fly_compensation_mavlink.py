"""Motor-lag and delay compensation over MAVLink: ``fly`` against the bundled vehicle (real
subprocesses, real UDP, lockstep).

The vehicle has either a 100 ms motor time constant in its rotor model (rotor speed follows its
command through a first-order lag, ``motor_time_constant_s`` in its TOML) or 40 ms of link
latency each way (``--link-latency-ms 40``, on vehicle time in lockstep): 80 ms from a state's
measurement to the effect of the setpoint computed from it. Plain UC-FAS diverges and the flight
supervision ends the flight (exit 3); the same controller told the lag or the delay in the
bridge's vehicle TOML (``--config``: ``motor_time_constant_s``, ``command_latency_s``) flies the
whole plan with a tracking error of micrometres (ground truth from the vehicle)."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest
from conftest import PYTHON, REPO

from sim_vehicle.config import VehicleConfig
from ucfas_mav.core.params import VehicleParams

ENV = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}
DURATION_S, SETTLE_S, RATE_HZ = 6.0, 3.0, 250.0
FLIGHT = ("--trajectory", "circle", "--duration", f"{DURATION_S:g}", "--settle", f"{SETTLE_S:g}",
          "--no-record", "--json", "--quiet")
#: Bound on the true position error after the settling time [m] (measured: lag 9.3e-6 RMS,
#: 2.3e-5 max; delay 6.9e-7 RMS, 7.6e-7 max).
RMS_BOUND_M, MAX_BOUND_M = 1e-4, 3e-4


def _controller_toml(path: Path, **known: float) -> Path:
    """The bridge's model of the default bundled vehicle, with the actuator facts ``known``."""
    v = VehicleConfig()
    VehicleParams(
        mass_kg=v.mass_kg, gravity_mps2=v.gravity_mps2, inertia_kgm2=v.inertia_kgm2, thrust_min_n=0.0,
        thrust_max_n=v.max_thrust_n, torque_max_nm=v.max_torque_nm, **known,
    ).save_toml(path)
    return path


def _fly(cwd: Path, config: Path, vehicle: tuple[str, ...]) -> tuple[int, dict]:
    proc = subprocess.run([PYTHON, "-m", "ucfas_mav", "fly", *FLIGHT, "--config", str(config), *vehicle],
                          cwd=cwd, env=ENV, capture_output=True, text=True, timeout=240)
    assert proc.stdout.strip(), proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc.returncode, json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.parametrize(
    ("vehicle_config", "link", "known"),
    [
        ({"motor_time_constant_s": 0.1}, (), {"motor_time_constant_s": 0.1}),
        ({}, ("--link-latency-ms", "40"), {"command_latency_s": 0.08}),
    ],
    ids=["motor-lag-100ms", "delay-80ms"],
)
def test_plain_ucfas_is_ended_and_the_compensated_one_flies_to_the_end(
    tmp_path: Path, vehicle_config: dict, link: tuple[str, ...], known: dict
) -> None:
    profile = tmp_path / "vehicle.toml"
    VehicleConfig().with_(**vehicle_config).save_toml(profile)
    vehicle = ("--profile", str(profile), *link)

    code, plain = _fly(tmp_path, _controller_toml(tmp_path / "plain.toml"), vehicle)
    assert code == 3 and not plain["ok"], plain["message"]
    assert plain["message"].startswith("flight supervision:"), plain["message"]

    code, comp = _fly(tmp_path, _controller_toml(tmp_path / "known.toml", **known), vehicle)
    assert code == 0 and comp["ok"], comp["message"]
    assert comp["controller"] == "ucfas"
    assert comp["track_samples"] >= round((DURATION_S - SETTLE_S) * RATE_HZ) - 2
    assert comp["true_samples"] == comp["track_samples"]
    assert comp["true_position_rms_m"] < RMS_BOUND_M, comp["true_position_rms_m"]
    assert comp["true_position_max_m"] < MAX_BOUND_M, comp["true_position_max_m"]
