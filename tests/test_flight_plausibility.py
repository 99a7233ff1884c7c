"""Telemetry plausibility: what a state may do after the one before it."""

from __future__ import annotations

import math
import random

import pytest

from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.types import VehicleState
from ucfas_mav.flight.plausibility import (
    LOCKSTEP_SLACK_PERIODS,
    PlausibilityLimits,
    TelemetryFilter,
    continuity_failure,
)

PARAMS = VehicleParams.paper()
LIMITS = PlausibilityLimits.for_vehicle(PARAMS)
DT = 0.004


def _hover(t: float, x: float = 0.0, vx: float = 0.0, roll: float = 0.0, p: float = 0.0) -> VehicleState:
    return VehicleState(t, (x, 0.0, -2.0), (vx, 0.0, 0.0), (roll, 0.0, 0.0), (p, 0.0, 0.0))


def test_limits_come_from_the_vehicle() -> None:
    assert LIMITS.accel_max_mps2 == pytest.approx(2 * (PARAMS.thrust_max_n / PARAMS.mass_kg + 9.8))
    j, q = PARAMS.inertia_kgm2, PARAMS.torque_max_nm
    assert LIMITS.ang_accel_max_radps2 == pytest.approx(tuple(2 * q[k] / j[k] for k in range(3)))


def test_continuity_bounds_are_the_physics_plus_tolerance() -> None:
    prev = _hover(1.0, vx=1.0)
    a = LIMITS.accel_max_mps2
    dt = 0.1
    # exactly at the bound: accepted; just beyond: rejected
    at = 1.0 * dt + 0.5 * a * dt * dt + LIMITS.position_tol_m
    assert continuity_failure(prev, _hover(1.1, x=at * 0.999, vx=1.0), LIMITS, dt) is None
    assert continuity_failure(prev, _hover(1.1, x=at * 1.001, vx=1.0), LIMITS, dt) == "position_jump"
    dv = a * dt + LIMITS.velocity_tol_mps
    assert continuity_failure(prev, _hover(1.1, x=0.1, vx=1.0 + dv * 1.001), LIMITS, dt) == "velocity_jump"
    dw = LIMITS.ang_accel_max_radps2[0] * dt + LIMITS.rate_tol_radps
    assert continuity_failure(prev, _hover(1.1, x=0.1, vx=1.0, p=dw * 1.001), LIMITS, dt) == "rate_jump"
    assert continuity_failure(prev, _hover(1.1, x=0.1, vx=1.0, roll=2.0), LIMITS, 0.004) == "attitude_jump"


def test_real_time_far_future_and_backwards_rejected_genuine_stream_unaffected() -> None:
    f = TelemetryFilter(LIMITS, lockstep=False, period_s=DT)
    host0 = 1000.0
    for k in range(100):
        assert f.check(_hover(5.0 + k * DT), host0 + k * DT + 0.001 * (k % 3)) is None
    # a spoof far ahead (plan time would jump past the end)
    assert f.check(_hover(5000.0), host0 + 100 * DT) == "time_ahead"
    assert f.check(_hover(5.0 + 50 * DT), host0 + 100 * DT) == "time_backwards"
    for k in range(100, 200):
        assert f.check(_hover(5.0 + k * DT), host0 + k * DT + 0.03) is None  # 30 ms late: fine
    assert f.rejected["time_ahead"] == 1 and f.rejected["time_backwards"] == 1


def test_real_time_clock_estimate_from_late_first_states_moves_to_the_stream() -> None:
    """The first states arrived 0.3 s late (a stall, a burst queued during the handshake):
    the genuine stream after them looks 0.3 s ahead. It is rejected for ``clock_reanchor_s``,
    then the estimate moves to it; a stream 2 s ahead never moves it."""
    f = TelemetryFilter(LIMITS, lockstep=False, period_s=DT)
    for k in range(10):
        assert f.check(_hover(5.0 + k * DT), 100.3 + k * DT) is None
    verdicts = [f.check(_hover(5.0 + k * DT), 100.0 + k * DT) for k in range(10, 400)]
    first = verdicts.index(None)
    assert set(verdicts[:first]) == {"time_ahead"}
    assert LIMITS.clock_reanchor_s <= first * DT < LIMITS.clock_reanchor_s + 2 * DT
    assert all(v is None for v in verdicts[first:]) and f.reanchored == 1
    g = TelemetryFilter(LIMITS, lockstep=False, period_s=DT)
    g.check(_hover(5.0), 100.0)
    assert all(g.check(_hover(7.0 + k * DT), 100.0 + k * DT) == "time_ahead" for k in range(1, 400))
    assert g.reanchored == 0


def test_real_time_clock_estimate_moves_through_jittery_reads() -> None:
    """A loaded host reads each state 0-120 ms late (seeded), after first states 0.3 s late.
    The run of rejected states never agrees on one offset within ``clock_tolerance_s``; the
    estimate still moves to the least-delayed of them after ``clock_reanchor_s``, and from
    then on the stream is believed."""
    rng = random.Random(7)
    f = TelemetryFilter(LIMITS, lockstep=False, period_s=DT)
    for k in range(10):
        assert f.check(_hover(5.0 + k * DT), 100.3 + k * DT) is None
    late = [rng.uniform(0.0, 0.12) for _ in range(1000)]
    verdicts = [f.check(_hover(5.0 + k * DT), 100.0 + k * DT + late[k]) for k in range(10, 1000)]
    first = verdicts.index(None)
    assert first * DT < LIMITS.clock_reanchor_s + 0.1 and f.reanchored == 1
    assert verdicts[first + 25:].count("time_ahead") == 0


def test_lockstep_one_period_per_setpoint() -> None:
    f = TelemetryFilter(LIMITS, lockstep=True, period_s=DT)
    assert f.check(_hover(2.0), 10.0) is None
    assert f.check(_hover(2.0 + DT), 10.0001, setpoints_since=1) is None
    assert f.check(_hover(2.0 + DT), 10.0002, setpoints_since=0) is None  # a re-delivery
    # a duplicating link may advance the vehicle up to LOCKSTEP_SLACK_PERIODS more; no further
    last, slack = 2.0 + DT, LOCKSTEP_SLACK_PERIODS
    assert f.check(_hover(last + (2 + slack) * DT), 10.0003, setpoints_since=1) == "time_ahead"
    assert f.check(_hover(last + (2 + slack) * DT), 10.0003, setpoints_since=2) is None
    last += (2 + slack) * DT
    assert f.check(_hover(last + (1 + slack) * DT), 10.0004, setpoints_since=1) is None


def test_reanchors_on_a_consistent_stream_after_a_continuity_failure_never_on_time() -> None:
    """A real impact: the velocity stops in one step; the states after it agree with each other."""
    f = TelemetryFilter(LIMITS, lockstep=False, period_s=DT)
    t, host = 1.0, 50.0
    f.check(_hover(t, vx=-40.0), host)
    accepted = []
    for k in range(1, 60):
        accepted.append(f.check(_hover(t + k * DT, x=-40.0 * DT), host + k * DT) is None)
    assert not accepted[0]
    assert all(accepted[30:]) and f.reanchored == 1
    # a stream far ahead in time never re-anchors
    g = TelemetryFilter(LIMITS, lockstep=False, period_s=DT)
    g.check(_hover(1.0), 0.0)
    assert all(g.check(_hover(900.0 + k * DT), k * DT) == "time_ahead" for k in range(1, 200))
    assert g.reanchored == 0


def test_nan_free_and_gimbal_lock() -> None:
    prev = VehicleState(0.0, (0, 0, 0), (0, 0, 0), (0.0, math.radians(89), 0.0), (0, 0, 0))
    new = VehicleState(0.004, (0, 0, 0), (0, 0, 0), (3.0, math.radians(89), -3.0), (0, 0, 0))
    assert continuity_failure(prev, new, LIMITS, 0.004) is None  # roll/yaw unbounded near gimbal lock
