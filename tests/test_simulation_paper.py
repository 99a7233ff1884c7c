"""The paper's experiment in process: UC-FAS, paper gains and vehicle, the spiral, 100 s at 250 Hz.

What limits the residual error (measured, see the ZOH tests): the zero-order hold of the
command over the 4 ms control period. The error scales with the period (halving it halves
the error), RK4 substeps change nothing, and the yaw residual matches the closed-form
ZOH prediction: the held input lags the continuous law by dt/2 on average, so
e'' + a1 e' + a0 e ~ -(dt/2) psi*''' and |e| = (dt/2) A W^3 / |a0 - W^2 + i a1 W|.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.gains import UCFASGains
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.reference.trajectories import Hover, PaperSpiral, Trajectory
from ucfas_mav.simulation import Scenario, SimulationResult, simulate

PARAMS = VehicleParams.paper()


def fly(
    kinematics: str = "zyx",
    *,
    duration_s: float = 100.0,
    rate_hz: float = 250.0,
    substeps: int = 1,
    scenario: Scenario | None = None,
) -> SimulationResult:
    controller = UCFASController(PARAMS, UCFASGains.paper(), kinematics=kinematics)  # type: ignore[arg-type]
    return simulate(
        controller,
        PaperSpiral(duration_s=duration_s),
        PARAMS,
        rate_hz=rate_hz,
        physics_substeps=substeps,
        scenario=scenario,
    )


@pytest.mark.parametrize("start", ["rest", pytest.param("reference", marks=pytest.mark.slow)])
def test_paper_spiral_tracked_below_a_micrometre(start: str) -> None:
    r = fly(scenario=Scenario(start=start))
    m = r.metrics(settle_s=10.0)
    assert not r.divergence
    assert r.steps == 25_000
    assert m.position_rms_m < 1e-6
    assert m.position_max_m < 2e-6
    assert m.yaw_rms_rad < 2e-5
    assert m.saturated_s == 0.0  # the spiral is gentle: never at the paper's 0.5 N m
    assert np.abs(r.torque_frd_nm).max() < 0.5
    assert r.diagnostics["u0"].min() > 9.0  # thrust always up


def test_residual_is_the_zero_order_hold() -> None:
    base = fly(duration_s=20.0).metrics(8.0)
    fine = fly(duration_s=20.0, rate_hz=500.0).metrics(8.0)
    sub = fly(duration_s=20.0, substeps=4).metrics(8.0)
    # halving the hold halves the error; refining the integrator does not change it
    assert base.position_rms_m / fine.position_rms_m == pytest.approx(2.0, rel=0.05)
    assert base.yaw_rms_rad / fine.yaw_rms_rad == pytest.approx(2.0, rel=0.05)
    assert sub.position_rms_m == pytest.approx(base.position_rms_m, rel=1e-3)
    assert sub.yaw_rms_rad == pytest.approx(base.yaw_rms_rad, rel=1e-3)
    # yaw: the held input lags by dt/2 -> closed-form amplitude through e'' + 9 e' + 20 e
    spiral = PaperSpiral()
    amp, w = spiral.describe()["yaw_amplitude_rad"], 2 * math.pi * spiral.describe()["yaw_frequency_hz"]
    a0, a1 = UCFASGains.paper().yaw
    predicted_rms = (0.5 / 250.0) * amp * w**3 / abs(complex(a0 - w * w, a1 * w)) / math.sqrt(2.0)
    assert base.yaw_rms_rad == pytest.approx(predicted_rms, rel=0.05)


def _zoh_altitude_error(e0: float, steps: int, dt: float) -> np.ndarray:
    """Exact sampled closed loop of e'' = u_k held, u_k = -20 e_k - 9 e'_k (paper A0 = [20 9])."""
    a0, a1 = UCFASGains.paper().z
    e, v, out = e0, 0.0, []
    for _ in range(steps):
        out.append(e)
        u = -a0 * e - a1 * v
        e, v = e + dt * v + 0.5 * dt * dt * u, v + dt * u
    return np.array(out)


@pytest.mark.parametrize(
    "traj",
    [Hover((1.0, -1.0, -2.0), yaw_rad=0.4, duration_s=4.0), PaperSpiral(duration_s=4.0)],
    ids=["hover", "spiral"],
)
def test_altitude_error_follows_the_designed_dynamics(traj: Trajectory) -> None:
    """z error from 0.1 m: e'' + 9 e' + 20 e = 0 (e = 0.1 (5 e^-4t - 4 e^-5t)) up to the hold.

    The sampled (ZOH) version of that linear loop matches the flight to 1e-7 m, so the only
    departure from the continuous design is the hold itself (0.3 % of the transient here).
    """
    controller = UCFASController(PARAMS, UCFASGains.paper())
    r = simulate(controller, traj, PARAMS, scenario=Scenario(initial_position_error_ned_m=(0.0, 0.0, 0.1)))
    t = r.time_s
    ez = r.position_error_ned_m[:, 2]  # NED z error = -(model z error); the law is linear
    np.testing.assert_allclose(ez, _zoh_altitude_error(0.1, r.steps, 1 / 250), atol=2e-7, rtol=0)
    np.testing.assert_allclose(ez, 0.1 * (5 * np.exp(-4 * t) - 4 * np.exp(-5 * t)), atol=5e-4, rtol=0)
    if isinstance(traj, Hover):  # level: the z loop is exactly decoupled from x, y, yaw
        assert np.abs(r.position_error_ned_m[:, :2]).max() < 1e-12
        assert np.abs(r.euler_rad[:, 2] - 0.4).max() < 1e-12


def test_as_printed_kinematics_is_worse_on_the_physical_plant() -> None:
    """The paper's printed Euler-rate matrix is the X-Y-Z one; on a real (Z-Y-X) rigid body the
    designed error dynamics no longer hold: mm-level error instead of sub-micrometre (documented)."""
    zyx = fly(duration_s=40.0).metrics(10.0)
    printed = fly("as-printed", duration_s=40.0).metrics(10.0)
    assert printed.position_rms_m > 1e-4
    assert printed.position_rms_m > 1000 * zyx.position_rms_m
    assert printed.yaw_rms_rad > 5 * zyx.yaw_rms_rad


def test_spiral_stays_unsaturated_with_a_realistic_thrust_range() -> None:
    """Thrust in [0, 2 m g] (no negative thrust, a common thrust-to-weight of 2): nothing changes."""
    real = PARAMS.with_(thrust_min_n=0.0, thrust_max_n=2.0 * PARAMS.weight_n)
    controller = UCFASController(real, UCFASGains.paper())
    r = simulate(controller, PaperSpiral(duration_s=20.0), real, scenario=Scenario(start="rest"))
    m = r.metrics(10.0)
    assert m.saturated_s == 0.0 and m.position_rms_m < 1e-6
    assert 0.8 * PARAMS.weight_n < r.thrust_n.min() and r.thrust_n.max() < 1.2 * PARAMS.weight_n
