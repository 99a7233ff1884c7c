"""``fly --controller / --gains / --poles``: the controller factory, its errors, and every
controller flown over real MAVLink on the bundled vehicle with a bit-identical ``replay --verify``."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from ucfas_mav.control.factory import CONTROLLER_CHOICES, ControllerChoiceError, make_controller, parse_poles
from ucfas_mav.core.gains import UCFASGains
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.log.reader import open_log
from ucfas_mav.log.replay import verify_log

REPO = Path(__file__).resolve().parent.parent
P = VehicleParams.paper()


def _run(*argv: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ucfas_mav", *argv], capture_output=True, text=True, timeout=timeout, cwd=REPO
    )


def test_poles_place_the_ucfas_loops() -> None:
    ctl = make_controller("ucfas", P, poles_text="z=-3,-4; x=-2,-3,-4,-5 yaw=-1+1j,-1-1j")
    eig = ctl.gains.eigenvalues()
    assert np.allclose(sorted(e.real for e in eig.z), [-4, -3])
    assert np.allclose(sorted(e.real for e in eig.x), [-5, -4, -3, -2])
    assert np.allclose(sorted(e.real for e in eig.y), [-5, -4, -3, -2])  # y follows x
    assert np.allclose(sorted(abs(e.imag) for e in eig.yaw), [1, 1])


def test_integral_pole_and_baseline_poles() -> None:
    ctl = make_controller("ucfas-integral", P, poles_text="integral=-1")
    assert ctl.integral is not None
    roots = np.roots([1.0, *reversed(ctl.integral.z)])
    assert np.allclose(sorted(roots.real), [-5, -4, -1])
    geo = make_controller("geometric", P, poles_text="xy=-2,-3")
    assert np.allclose(sorted(r.real for r in geo.gains.eigenvalues(P)["north"]), [-3, -2])
    casc = make_controller("cascade", P, poles_text="xy=-2,-3,-4,-5 integrator=-0.3")
    from ucfas_mav.control.cascade import eigenvalues

    assert np.allclose(sorted(eigenvalues(casc.gains)["north"].real), [-5, -4, -3, -2, -0.3])


@pytest.mark.parametrize(
    ("name", "text", "match"),
    [
        ("ucfas", "z=-4", "needs 2 poles"),
        ("ucfas", "q=-1,-2", "no pole set 'q'"),
        ("ucfas", "z=-4,5", "negative real"),
        ("ucfas", "z=a,b", "not numbers"),
        ("ucfas", "z", "key=p1"),
        ("ucfas", "z=-1,-2 z=-1,-2", "twice"),
        ("geometric", "xy=-1+1j,-1-1j", "must be real"),
        ("nope", "z=-1,-2", "unknown controller"),
    ],
)
def test_bad_poles_are_clear_errors(name: str, text: str, match: str) -> None:
    with pytest.raises(ControllerChoiceError, match=match):
        make_controller(name, P, poles_text=text)


def test_gains_files_for_every_controller(tmp_path: Path) -> None:
    f = tmp_path / "ucfas.toml"
    gains = UCFASGains.from_poles(z=[-3, -4], yaw=[-3, -4], x=[-2, -3, -4, -5])
    f.write_text(tomli_w.dumps({"gains": gains.to_dict(), "integral": {"max_dt_s": 0.02}}))
    assert make_controller("ucfas", P, gains_path=f).gains == gains
    assert make_controller("ucfas-integral", P, gains_path=f).integral.max_dt_s == 0.02
    geo = make_controller("geometric", P).to_config()
    f.write_text(tomli_w.dumps(geo["gains"]))
    assert make_controller("geometric", P, gains_path=f).to_config() == geo
    casc = make_controller("cascade", P).to_config()
    f.write_text(tomli_w.dumps({"gains": json.loads(json.dumps(casc["gains"]))}))
    assert make_controller("cascade", P, gains_path=f).to_config() == json.loads(json.dumps(casc))
    f.write_text(tomli_w.dumps({"z": [1.0, -2.0], "yaw": [20.0, 9.0], "x": [1680.0, 1066.0, 251.0, 26.0],
                                "y": [1.0, 2.0, 3.0, 4.0]}))
    with pytest.raises(ControllerChoiceError, match="Hurwitz"):
        make_controller("ucfas", P, gains_path=f)
    with pytest.raises(ControllerChoiceError, match="no such gains file"):
        make_controller("ucfas", P, gains_path=tmp_path / "missing.toml")
    with pytest.raises(ControllerChoiceError, match="not both"):
        make_controller("ucfas", P, gains_path=f, poles_text="z=-1,-2")
    assert parse_poles("x=-5,-6,-7,-8", "ucfas")["x"] == (-5, -6, -7, -8)


def test_fly_rejects_bad_poles_before_connecting(tmp_path: Path) -> None:
    out = _run("fly", "--poles", "z=-4", "--logs", str(tmp_path), "--quiet", timeout=60)
    assert out.returncode == 2 and "needs 2 poles" in out.stderr
    assert not list(tmp_path.glob("*.mcap"))
    out = _run("fly", "--controller", "pid", "--quiet", timeout=60)
    assert out.returncode == 2 and "invalid choice" in out.stderr


@pytest.mark.slow
@pytest.mark.parametrize("name", CONTROLLER_CHOICES)
def test_each_controller_flies_over_mavlink_and_replays_bit_identical(tmp_path: Path, name: str) -> None:
    logs = tmp_path / "logs"
    extra = ("--poles", "z=-3,-4") if name.startswith("ucfas") else ()
    fly = _run("fly", "--controller", name, *extra, "--trajectory", "hover", "--duration", "2",
               "--logs", str(logs), "--json")
    assert fly.returncode == 0, fly.stderr
    summary = json.loads(fly.stdout)
    assert summary["ok"] and summary["controller"] == name and summary["position_rms_m"] < 1e-3
    (log_path,) = logs.glob("*_sim.mcap")
    with open_log(log_path) as log:
        run = log.run
        assert run is not None and run.extra["controller"] == name
        cls = run.controller_class
        config = run.controller_config
    rebuilt = make_controller(name, VehicleParams.from_dict(config["params"]),
                              poles_text=extra[1] if extra else None)
    assert cls == f"{type(rebuilt).__module__}:{type(rebuilt).__qualname__}"
    assert json.loads(json.dumps(rebuilt.to_config())) == config
    with open_log(log_path) as log:
        result = verify_log(log)
    assert result.ok and result.compared > 400, result.describe()


@pytest.mark.slow
def test_compensation_options_from_the_vehicle_toml_are_flown_and_replayed(tmp_path: Path) -> None:
    """``--config`` with a motor lag and a delay: the controller's config in the log carries them and
    ``replay --verify`` rebuilds the compensated controller bit for bit."""
    cfg = tmp_path / "vehicle.toml"
    P.with_(motor_time_constant_s=0.02, command_latency_s=0.004).save_toml(cfg)
    logs = tmp_path / "logs"
    fly = _run("fly", "--controller", "ucfas-dob", "--config", str(cfg), "--trajectory", "hover",
               "--duration", "2", "--logs", str(logs), "--json")
    assert fly.returncode == 0, fly.stderr
    assert json.loads(fly.stdout)["position_rms_m"] < 1e-2
    (log_path,) = logs.glob("*_sim.mcap")
    with open_log(log_path) as log:
        params = log.run.controller_config["params"]
        assert params["motor_time_constant_s"] == 0.02 and params["command_latency_s"] == 0.004
        result = verify_log(log)
    assert result.ok and result.compared > 400, result.describe()


@pytest.mark.slow
def test_motor_lag_100ms_flies_over_mavlink_with_compensation() -> None:
    """The bundled vehicle with a 100 ms motor lag (plain UC-FAS's x loop is unstable there: in process
    it diverges after 25 s, tests/test_controller_compensation.py), the observer told the lag."""
    from ucfas_mav.bench import BenchCase, run_case
    from ucfas_mav.simulation import Scenario

    res = run_case(BenchCase("ucfas-dob-comp", "spiral", P, Scenario(motor_time_constant_s=0.1),
                             duration_s=15.0, settle_s=5.0, transport="mavlink"))
    assert res.status == "ok", res.divergence_reason or res.error
    assert res.metrics is not None and res.metrics.position_rms_m < 1e-3


@pytest.mark.slow
def test_the_velocity_filter_is_flown_on_the_realistic_profile_and_replayed(tmp_path: Path) -> None:
    """``--poles velocity-filter=-10`` on the realistic vehicle (navigation filter, wind): the log
    records the wrapper and its inner controller, and ``replay --verify`` rebuilds both bit for bit."""
    from sim_vehicle.config import VehicleConfig
    from ucfas_mav.control.state_filter import VelocityFilteredController

    profile = tmp_path / "mocap.toml"
    VehicleConfig.profile("realistic").with_(ekf2_evp_noise_m=0.01).save_toml(profile)
    logs = tmp_path / "logs"
    fly = _run("fly", "--profile", str(profile), "--controller", "ucfas-dob",
               "--poles", "velocity-filter=-10", "--trajectory", "hover", "--duration", "4",
               "--logs", str(logs), "--json")
    assert fly.returncode == 0, fly.stderr
    summary = json.loads(fly.stdout)
    assert summary["ok"] and summary["true_position_rms_m"] < 0.02
    (log_path,) = logs.glob("*_sim.mcap")
    with open_log(log_path) as log:
        run = log.run
        assert run.controller_class == "ucfas_mav.control.state_filter:VelocityFilteredController"
        assert run.controller_config["velocity_filter"]["pole_radps"] == -10.0
        assert run.controller_config["inner"]["observer"] is not None
        rebuilt = VelocityFilteredController.from_config(run.controller_config)
        assert rebuilt.to_config() == run.controller_config
        result = verify_log(log)
    assert result.ok and result.compared > 800, result.describe()
