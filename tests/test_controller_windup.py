"""Integral action through a large transient under motor lag (the bench's large-error case).

The case: ``ucfas-mav bench --controllers ucfas ucfas-integral --references large-error
--motor-lag 0.03 --duration 10``: plain UC-FAS recovered, UC-FAS with integral action
tumbled and diverged at about 3 s (the augmented rows' extra gain on the 3 m / 1 rad
initial error). Reproduced in process with the bench's own reference and controller.
"""

from __future__ import annotations

import numpy as np
import pytest

from ucfas_mav.bench import RECOVERY_THRESHOLD_M, make_controller, make_reference
from ucfas_mav.control.ucfas import IntegralAction, UCFASController
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.simulation import Scenario, SimulationResult, simulate

P = VehicleParams.paper()


def _large_error(controller, *, lag_s: float, duration_s: float = 10.0, **scenario) -> SimulationResult:
    trajectory, fields = make_reference("large-error", duration_s)
    return simulate(
        controller, trajectory, P, duration_s=duration_s,
        scenario=Scenario(motor_time_constant_s=lag_s, **fields, **scenario),
    )


def _error_m(r: SimulationResult) -> np.ndarray:
    return np.linalg.norm(r.position_ned_m - r.reference_position_ned_m, axis=1)


def _recovery_s(r: SimulationResult) -> float:
    err = _error_m(r)
    above = np.nonzero(err >= RECOVERY_THRESHOLD_M)[0]
    return float(r.time_s[above[-1] + 1]) if above.size else 0.0


@pytest.mark.parametrize("lag_s", [0.03, 0.05])
def test_integral_recovers_from_the_large_error_start_under_motor_lag(lag_s: float) -> None:
    plain = _large_error(make_controller("ucfas", P), lag_s=lag_s)
    integ = _large_error(make_controller("ucfas-integral", P), lag_s=lag_s)
    assert not plain.divergence
    assert not integ.divergence, integ.divergence_reason
    err = _error_m(integ)
    assert err.max() <= 3.0 + 1e-9  # never farther than the initial 3 m
    assert err[-250:].max() < 1e-4  # the last second
    assert _recovery_s(integ) <= _recovery_s(plain) + 0.1 < 2.0
    yaw_err = np.remainder(integ.euler_rad[:, 2] - integ.reference_yaw_rad + np.pi, 2 * np.pi) - np.pi
    assert np.abs(yaw_err[-250:]).max() < 1e-3
    # held during the transient, engaged once inside the band, and engaged at the end
    engaged = integ.diagnostics["integral_engaged"]
    assert engaged[0] == 0 and engaged[-250:].all()


def test_the_band_and_the_correction_clip_are_both_needed() -> None:
    """Switched off (out of reach) they give the unconditioned augmented law, which fails in
    The case (no recovery at 30 ms, divergence at 50 ms); with only the error band off it still
    diverges at 50 ms. So the test above is not vacuous."""
    big = {"z_limit_mps2": 1e6, "yaw_limit_radps2": 1e6, "xy_limit_mps2": 1e6}
    wide = {"engage_position_m": 1e6, "engage_yaw_rad": 4.0}
    r = _large_error(UCFASController(P, integral=IntegralAction(**big, **wide)), lag_s=0.03)
    assert r.divergence or _error_m(r)[-250:].min() > 1.0
    r = _large_error(UCFASController(P, integral=IntegralAction(**big, **wide)), lag_s=0.05)
    assert r.divergence
    r = _large_error(UCFASController(P, integral=IntegralAction(**wide)), lag_s=0.05)
    assert r.divergence


def test_integral_still_removes_a_mass_mismatch_after_the_transient() -> None:
    """Large-error start, 30 ms lag, plant 10 % heavier: plain UC-FAS keeps its steady error
    (0.1 g / a0 = 4.9 cm low), the integral action removes it."""
    plain = _large_error(make_controller("ucfas", P), lag_s=0.03, duration_s=15.0, mass_scale=1.1)
    integ = _large_error(make_controller("ucfas-integral", P), lag_s=0.03, duration_s=15.0, mass_scale=1.1)
    assert not plain.divergence and not integ.divergence
    assert _error_m(plain)[-250:].min() == pytest.approx(0.1 * P.gravity_mps2 / 20.0, rel=0.05)
    assert _error_m(integ)[-250:].max() < 1e-3


def _x_loop_growth_rate(row: tuple[float, ...], lag_s: float) -> float:
    """Largest real part [1/s] of the x-loop roots with a first-order torque lag near hover:
    s^n (lag s + 1) + row(s) = 0 (snap lags the commanded one; paper-order row)."""
    n = len(row)
    poly = np.zeros(n + 2)
    poly[0], poly[1] = lag_s, 1.0
    for k, a in enumerate(row):
        poly[n + 1 - k] += a
    return float(np.roots(poly).real.max())


def test_spiral_with_100_ms_lag_is_a_linear_stability_limit_not_wind_up() -> None:
    """G's second case (spiral, --motor-lag 0.1) diverges for plain UC-FAS too (at 25 s of 30):
    the linearized x loop is unstable with 100 ms of torque lag for both rows, faster for the
    augmented one; anti-windup cannot fix that (the integral stays ~1e-6 m s until it is gone).
    At 30 and 50 ms both are stable."""
    plain_row = UCFASController(P).gains.x
    aug_row = IntegralAction().x
    for lag in (0.03, 0.05):
        assert _x_loop_growth_rate(plain_row, lag) < -1.0 and _x_loop_growth_rate(aug_row, lag) < -1.0
    plain, aug = _x_loop_growth_rate(plain_row, 0.1), _x_loop_growth_rate(aug_row, 0.1)
    assert 0.0 < plain < aug
    # the simulated spiral: growth from the start, integral tiny while it grows
    trajectory, _ = make_reference("spiral", 10.0)
    r = simulate(
        make_controller("ucfas-integral", P), trajectory, P, duration_s=10.0,
        scenario=Scenario(motor_time_constant_s=0.1),
    )
    err = _error_m(r)
    assert err[-250:].max() > 10 * err[250:500].max() > 0.0  # growing
    assert np.abs(r.diagnostics["integral_xy_m_s"]).max() < 1e-3
