"""Known motor lag and transport delay (VehicleParams.motor_time_constant_s / command_latency_s):
UC-FAS leads the lag and predicts over the delay. In process: the two cases that diverge
without it (80 ms latency, 100 ms motor lag) fly to the end; the actuator model's pieces."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from ucfas_mav.control.compensation import ActuatorModel, shift_reference
from ucfas_mav.control.observer import DisturbanceObserver
from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.params import ParamsError, VehicleParams
from ucfas_mav.core.types import ReferenceSample
from ucfas_mav.reference.trajectories import make_trajectory
from ucfas_mav.simulation import Scenario, simulate

P = VehicleParams.paper()
SPIRAL = make_trajectory("spiral", duration_s=30.0)


def _fly(params: VehicleParams, scenario: Scenario, observer: DisturbanceObserver | None = None,
         duration_s: float = 20.0):
    ctl = UCFASController(params, observer=observer)
    return simulate(ctl, SPIRAL, P, duration_s=duration_s, scenario=scenario)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("scenario", "known", "duration_s", "bound_m"),
    [
        (Scenario(latency_steps=20), {"command_latency_s": 0.08}, 8.0, 1e-5),  # plain diverges at 5.7 s
        (Scenario(motor_time_constant_s=0.1), {"motor_time_constant_s": 0.1}, 30.0, 1e-6),  # plain: 25 s
    ],
    ids=["latency-80ms", "motor-lag-100ms"],
)
def test_diverging_cases_fly_to_the_end_with_compensation(
    scenario: Scenario, known: dict, duration_s: float, bound_m: float
) -> None:
    plain = _fly(P, scenario, duration_s=duration_s)
    assert plain.divergence  # as the bench found
    for observer in (None, DisturbanceObserver()):
        res = _fly(P.with_(**known), scenario, observer, duration_s)
        assert not res.divergence and res.steps == round(duration_s * 250)
        assert res.metrics(settle_s=min(10.0, duration_s / 2)).position_rms_m < bound_m


def test_compensation_with_nothing_to_compensate_is_harmless() -> None:
    """Lead and prediction with the plant's own lag and delay: nominal-class accuracy."""
    res = _fly(P.with_(motor_time_constant_s=0.03, command_latency_s=0.008),
               Scenario(motor_time_constant_s=0.03, latency_steps=2))
    assert res.metrics(settle_s=10.0).position_rms_m < 2e-7


def test_params_round_trip_and_validation(tmp_path: Path) -> None:
    params = P.with_(motor_time_constant_s=0.025, command_latency_s=0.012)
    f = tmp_path / "v.toml"
    params.save_toml(f)
    assert VehicleParams.load_toml(f) == params
    assert "motor_time_constant_s = 0.025" in f.read_text()
    P.save_toml(f)
    assert "motor_time_constant_s" not in f.read_text() and VehicleParams.load_toml(f) == P
    ctl = UCFASController(params, observer=DisturbanceObserver())
    assert UCFASController.from_config(ctl.to_config()).params == params
    for bad in (-0.01, 1.5, math.nan, True):
        with pytest.raises(ParamsError):
            P.with_(command_latency_s=bad)


def test_reference_shift_is_the_taylor_series() -> None:
    traj = make_trajectory("figure8", duration_s=30.0)
    r0, r1 = traj.sample(5.0), traj.sample(5.08)
    s = shift_reference(r0, 0.08)
    assert s.time_s == pytest.approx(5.08)
    assert math.dist(s.position_ned_m, r1.position_ned_m) < 1e-6
    assert math.dist(s.velocity_ned_mps, r1.velocity_ned_mps) < 1e-5
    assert abs(s.yaw_rad - r1.yaw_rad) < 1e-6
    assert shift_reference(r0, 0.0) is r0


def test_actuator_model_delay_and_lag() -> None:
    act = ActuatorModel(tau_s=0.05, delay_s=0.01, idle=(6.0, 0.0, 0.0, 0.0))
    assert act.effective(0.0) == (6.0, 0.0, 0.0, 0.0)
    act.push(0.0, (8.0, 0.1, 0.0, 0.0))
    assert act.effective(0.005) == (8.0, 0.1, 0.0, 0.0)  # the first command fills the delay
    act.push(0.004, (9.0, 0.0, 0.0, 0.0))
    assert act.effective(0.0139) == (8.0, 0.1, 0.0, 0.0) and act.effective(0.014) == (9.0, 0.0, 0.0, 0.0)
    y = act.advance(0.024)  # 8 N from 0 to 0.014 (no change from 8), then 9 N for 0.010 s
    assert y[0] == pytest.approx(9.0 + (8.0 - 9.0) * math.exp(-0.010 / 0.05))
    assert y[1] == pytest.approx(0.1 * math.exp(-0.010 / 0.05))


def test_reference_sample_defaults_shift() -> None:
    r = ReferenceSample(1.0, (1.0, 2.0, 3.0), (0.5, 0.0, 0.0), yaw_rad=0.2, yaw_rate_radps=0.1)
    s = shift_reference(r, 0.5)
    assert s.position_ned_m == (1.25, 2.0, 3.0) and s.yaw_rad == pytest.approx(0.25)
