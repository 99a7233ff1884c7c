"""The disturbance observer's design (continuous gains from the lemma, discrete gains placing exp(p h))
and the controller's inlined observer against the readable ReferenceObserver, step by step."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ucfas_mav.control.observer import (
    DisturbanceObserver,
    ReferenceObserver,
    continuous_gains,
    discrete_gains,
)
from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.gains import GainDesignError
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.reference.trajectories import make_trajectory
from ucfas_mav.simulation import Scenario, simulate

P = VehicleParams.paper()


def test_continuous_gains_place_the_poles() -> None:
    k0, k1, k2 = continuous_gains((-5.0, -6.0, -7.0))
    assert np.allclose(np.sort(np.roots([1.0, k2, k1, k0]).real), [-7, -6, -5])


@pytest.mark.parametrize("poles", [(-25.0, -28.0, -30.0), (-8.0 + 6.0j, -8.0 - 6.0j, -12.0)])
@pytest.mark.parametrize("h", [0.001, 0.004, 0.0173, 0.05])
def test_discrete_gains_place_exp_poles(h: float, poles: tuple) -> None:
    l1, l2, l3 = discrete_gains(poles, h)
    a = np.array([[1.0, h, h * h / 2], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    lc = np.outer([l1, l2, l3], [1.0, 0.0, 0.0])
    eig = np.sort_complex(np.linalg.eigvals((np.eye(3) - lc) @ a))
    assert np.allclose(eig, np.sort_complex(np.exp(np.array(poles) * h)), rtol=1e-9, atol=1e-12)


def test_config_round_trip_and_errors() -> None:
    obs = DisturbanceObserver(translation_poles=(-1, -2, -3), max_dt_s=0.1)
    assert DisturbanceObserver.from_dict(obs.to_dict()) == obs
    ctl = UCFASController(P, observer=obs)
    assert UCFASController.from_config(ctl.to_config()).observer == obs
    legacy = UCFASController(P).to_config()
    del legacy["observer"]  # logs written before the observer existed
    assert UCFASController.from_config(legacy).observer is None
    for bad in ({"translation_poles": (-1, -2)}, {"rotation_poles": (-1, 2, -3)}, {"max_accel_mps2": 0},
                {"max_dt_s": math.nan}, {"rotation_poles": (-1 + 1j, -1 - 1j, -2)}):
        with pytest.raises(GainDesignError):
            DisturbanceObserver(**bad)
    with pytest.raises(GainDesignError, match="unknown observer key"):
        DisturbanceObserver.from_dict({"poles": 1})


def test_inlined_observer_matches_the_reference() -> None:
    """Disturbances, noise and a saturated large-error start (frozen estimates) included."""
    obs = DisturbanceObserver()
    vehicle = P.with_(thrust_min_n=0.0, thrust_max_n=14.5, torque_max_nm=(0.1, 0.1, 0.05))
    ctl = UCFASController(vehicle, observer=obs)
    ref_obs = ReferenceObserver(obs, P.mass_kg, P.gravity_mps2, P.inertia_kgm2)
    worst = [0.0]
    counts = {"frozen": 0, "steps": 0}

    def tap(k, seen, ref, out, _dt) -> None:
        est = ref_obs.update(seen.time_s, seen.velocity_ned_mps, seen.rates_frd_radps)
        d = out.diagnostics
        got = (*d.disturbance_accel_ned_mps2, *d.disturbance_accel_rate_ned_mps3,
               *d.disturbance_angular_accel_frd_radps2)
        want = (*est.accel_ned_mps2, *est.accel_rate_ned_mps3, *est.angular_accel_frd_radps2)
        worst[0] = max(worst[0], max(abs(a - b) / (1.0 + abs(b)) for a, b in zip(got, want)))
        frozen = int(out.limits) != 0
        counts["frozen"] += frozen
        counts["steps"] += 1
        c = out.command
        ref_obs.commit(seen.euler_rad, seen.rates_frd_radps, c.thrust_n, c.torque_frd_nm, frozen)

    sc = Scenario(mass_scale=1.1, inertia_scale=1.2, wind_ned_mps=(2, 0, 0), drag_nspm=0.1, gust_std_mps=0.5,
                  position_noise_std_m=0.005, velocity_noise_std_mps=0.01, euler_noise_std_rad=0.002,
                  rates_noise_std_radps=0.005, initial_position_error_ned_m=(2, -2, 1),
                  initial_euler_error_rad=(0, 0, 1), torque_frd_nm=(0.003, 0.0, -0.002))
    traj = make_trajectory("spiral", duration_s=8.0)
    res = simulate(ctl, traj, vehicle, duration_s=8.0, scenario=sc, on_step=tap)
    assert not res.divergence
    assert counts["frozen"] > 10 and counts["steps"] == res.steps
    assert worst[0] < 1e-9
    assert counts["frozen"] < counts["steps"] // 2
    # the mass error seen as a force: the thrust commanded for 1.1 m falls short by 0.1 g (NED +z)
    assert abs(np.mean(res.diagnostics["disturbance_accel_ned_mps2"][-500:, 2]) - 0.1 * 9.8) < 0.3  # gusts
