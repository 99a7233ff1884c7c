"""RoEA slices and volumes, the feasibility gain design, and the pre-flight check."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.gains import UCFASGains
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.feasibility.bounds import derive_bounds
from ucfas_mav.feasibility.design import fastest_feasible_scale, gains_for_scale, tradeoff
from ucfas_mav.feasibility.membership import FEASIBLE, FeasibilityProblem
from ucfas_mav.feasibility.preflight import applicable, preflight, simulation_start_error
from ucfas_mav.feasibility.roea import plot_slices, slice_2d, volume_estimate
from ucfas_mav.feasibility.sweep import BUNDLED_VEHICLE
from ucfas_mav.reference.plan import FlightPlan
from ucfas_mav.reference.trajectories import Transition, make_trajectory
from ucfas_mav.simulation import Scenario


@pytest.fixture(scope="module")
def problem():
    p = VehicleParams.paper()
    return FeasibilityProblem(derive_bounds(p), UCFASGains.paper(), p.gravity_mps2)


def test_slice_is_the_decision_of_its_grid(problem, tmp_path):
    sl = slice_2d(problem, (0, 1), (-2.0, 2.0), (-4.0, 4.0), n=21)
    e0 = np.zeros((1, 12))
    e0[0, 0], e0[0, 1] = sl.u[5], sl.v[13]
    assert sl.status[13, 5] == problem.decide(e0).status[0]
    assert sl.status[10, 10] == FEASIBLE  # the origin is inside
    assert 0.0 < sl.inside_fraction < 1.0
    png = plot_slices([("R_z", sl)], tmp_path / "s.png")
    assert png.stat().st_size > 1000
    # the z loop's u0 bounds are linear in (z, z'): R_z is convex, symmetric about the origin only
    # when the u0 range is symmetric about g (it is not: u0_min is close to 0), so z > 0 (too high) is tighter
    assert sl.status[10, 15] != FEASIBLE or sl.status[10, 5] == FEASIBLE


def test_volume_grows_with_a_smaller_box(problem):
    big = volume_estimate(problem, "z", [3.0, 6.0], samples=4000)
    small = volume_estimate(problem, "z", [0.2, 0.4], samples=4000)  # u0 >= g - 4 - 3.6 > u0_min
    assert small.fraction > big.fraction
    assert small.fraction == pytest.approx(1.0)
    assert big.volume == pytest.approx(big.fraction * 72.0)
    with pytest.raises(ValueError):
        volume_estimate(problem, "x", [1.0, 2.0])


def test_gain_design_tradeoff_and_fastest_scale():
    assert gains_for_scale(1.0) == UCFASGains.paper()
    b = derive_bounds(VehicleParams.paper())
    pts = tradeoff(b, 9.8, [0.5, 1.0, 2.0], {"z": [2.0, 4.0]}, samples=1500)
    fr = [p.fractions["z"] for p in pts]
    assert fr[0] > fr[1] > fr[2]  # faster poles, smaller region
    assert [p.slowest_rate_per_s for p in pts] == [2.0, 4.0, 8.0]
    hw = np.zeros(12)
    hw[0], hw[4] = 0.2, 0.3
    s, gains = fastest_feasible_scale(b, 9.8, hw, draws=100, iterations=10)
    inside = FeasibilityProblem(b, gains, 9.8)
    faster = FeasibilityProblem(b, gains_for_scale(s * 1.05), 9.8)
    corners = np.zeros((4, 12))
    corners[:, 0] = [0.2, 0.2, -0.2, -0.2]
    corners[:, 4] = [0.3, -0.3, 0.3, -0.3]
    assert np.all(inside.decide(corners).feasible)
    rng = np.random.default_rng(0)
    probe = np.zeros((400, 12))
    probe[:, [0, 4]] = rng.uniform(-1, 1, size=(400, 2)) * [0.2, 0.3]
    assert not np.all(faster.decide(np.vstack([corners, probe])).feasible)


def test_preflight_accepts_the_spiral_and_names_a_violation():
    plan = FlightPlan(make_trajectory("spiral"), (0.0, 0.0, 0.0), 0.0)
    ok = preflight(plan, BUNDLED_VEHICLE, UCFASGains.paper())
    assert ok.ok and "inside the region" in ok.message
    hop = Transition.rest_to_rest((0.0, 0.0, -1.0), (4.0, 0.0, -1.0), 0.8)
    bad = preflight(hop, BUNDLED_VEHICLE, UCFASGains.paper())
    assert not bad.ok
    assert bad.verdict.constraint in bad.message and "t = " in bad.message
    assert 0.0 <= bad.verdict.time_s <= 0.8


def test_simulation_start_error_is_the_scenario_error():
    p = VehicleParams.paper()
    ctrl = UCFASController(p)
    assert applicable(ctrl)
    traj = make_trajectory("hover")
    e0 = simulation_start_error(ctrl, traj, p, Scenario(initial_position_error_ned_m=(0.5, -0.2, 0.3)))
    want = np.zeros(12)
    want[0], want[4], want[8] = -0.3, 0.5, 0.2  # model frame: z up, y flipped
    np.testing.assert_allclose(e0, want, atol=1e-12)
    tilt = simulation_start_error(ctrl, traj, p, Scenario(initial_euler_error_rad=(0.0, 0.1, 0.0)))
    # pitch 0.1 rad nose up in NED is theta_m = -0.1: x'' = u0 tan(theta_m) = -g tan(0.1)
    assert tilt[6] == pytest.approx(-9.8 * math.tan(0.1), rel=1e-9)
