"""Setpoint encoding, the hold-level fallback and the flight plan, checked numerically."""

from __future__ import annotations

import dataclasses
import math
import os

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil

from ucfas_mav.core.frames import euler_zyx_to_quat, quat_to_euler_zyx
from ucfas_mav.core.rigid_body import RigidBody, RigidBodyState
from ucfas_mav.core.types import Command, FlightPhase, VehicleState
from ucfas_mav.mavlink.link import setpoint_message
from ucfas_mav.mavlink.setpoints import (
    ATTITUDE_IGNORE,
    HoldLevel,
    RatesThrustEncoder,
    ThrustTorqueEncoder,
)
from ucfas_mav.reference.plan import FlightPlan, PlanOptions, recovery_transition
from ucfas_mav.reference.trajectories import PaperSpiral

J = (0.0019005, 0.0019536, 0.0036894)
M, G = 0.625, 9.8


def _state(
    rates: tuple[float, float, float], euler: tuple[float, float, float] = (0.0, 0.0, 0.0)
) -> VehicleState:
    return VehicleState(0.0, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), euler, rates)


def test_rates_one_period_ahead_match_the_rigid_body_derivative() -> None:
    """(w_cmd - w) / dt equals the rigid body's angular acceleration (finite difference, RK4)."""
    rates = (0.7, -0.4, 1.1)
    torque = (0.013, -0.021, 0.008)
    for dt in (1e-3, 1e-4, 1e-5):
        enc = RatesThrustEncoder(M, G, J, 0.5, dt, rate_max_radps=(50.0, 50.0, 50.0))
        w_cmd, _, clamped = enc.rates_thrust(_state(rates), Command(M * G, torque))
        assert not clamped
        body = RigidBody(
            M, J, G, RigidBodyState((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), rates)
        )
        body.step(dt, M * G, torque)
        w_true = body.state.rates_frd_radps
        for i in range(3):
            fd = (w_true[i] - rates[i]) / dt
            predicted = (w_cmd[i] - rates[i]) / dt
            # first-order prediction: error O(dt) relative to the angular acceleration
            assert predicted == pytest.approx(fd, rel=60 * dt, abs=1e-9)


def test_rates_thrust_normalization_and_clamps() -> None:
    hover = 0.42
    enc = RatesThrustEncoder(M, G, J, hover, 0.004)
    _, thrust, clamped = enc.rates_thrust(_state((0.0, 0.0, 0.0)), Command(M * G, (0.0, 0.0, 0.0)))
    assert thrust == pytest.approx(hover) and not clamped  # weight -> hover thrust
    _, thrust, _ = enc.rates_thrust(_state((0.0, 0.0, 0.0)), Command(2 * M * G, (0.0, 0.0, 0.0)))
    assert thrust == pytest.approx(2 * hover)
    w, thrust, clamped = enc.rates_thrust(_state((0.0, 0.0, 0.0)), Command(100.0, (5.0, -5.0, 5.0)))
    assert clamped and thrust == 1.0
    assert w == pytest.approx(tuple(s * m for s, m in zip((1, -1, 1), enc.rate_max_radps)))
    w, thrust, clamped = enc.rates_thrust(_state((0.0, 0.0, 0.0)), Command(-3.0, (0.0, 0.0, 0.0)))
    assert thrust == 0.0 and clamped
    w, thrust, _ = enc.rates_thrust(_state((0.0, 0.0, 0.0)), Command(float("nan"), (0.0, 0.0, 0.0)))
    assert w == (0.0, 0.0, 0.0) and thrust == hover and enc.counters.nonfinite == 1
    mav = mavutil.mavlink.MAVLink(None, 1, 191)
    s = _state((0.1, 0.2, 0.3))
    sp = enc.setpoint(dataclasses.replace(s, time_s=123.456789), Command(M * G, (0.0, 0.0, 0.0)))
    assert sp.time_boot_ms == 123_456
    msg = setpoint_message(sp, 1, 1)  # what the link packs
    assert msg.type_mask == ATTITUDE_IGNORE and msg.time_boot_ms == 123_456
    assert (msg.target_system, msg.target_component) == (1, 1)
    parsed = mavutil.mavlink.MAVLink(None).parse_buffer(msg.pack(mav))[0]
    assert parsed.body_roll_rate == pytest.approx(0.1 + 0.004 * (-(J[2] - J[1]) * 0.2 * 0.3) / J[0], rel=1e-6)


def test_thrust_torque_normalization_exact_and_clamped() -> None:
    enc = ThrustTorqueEncoder(12.25, (0.5, 0.4, 0.1), M * G)
    c, clamped = enc.controls(Command(6.125, (0.25, -0.1, 0.05)))
    assert c == [0.25 / 0.5, -0.1 / 0.4, 0.05 / 0.1, 6.125 / 12.25, 0.0, 0.0, 0.0, 0.0] and not clamped
    c, clamped = enc.controls(Command(20.0, (1.0, -1.0, 0.0)))
    assert c[:4] == [1.0, -1.0, 0.0, 1.0] and clamped
    c, clamped = enc.controls(Command(-1.0, (0.0, 0.0, 0.0)))
    assert c[3] == 0.0 and clamped
    c, _ = enc.controls(Command(3.0, (float("inf"), 0.0, 0.0)))
    assert c[:4] == [0.0, 0.0, 0.0, M * G / 12.25] and enc.counters.nonfinite == 1
    with pytest.raises(ValueError):
        ThrustTorqueEncoder(0.0, (0.5, 0.5, 0.5), 1.0)
    mav = mavutil.mavlink.MAVLink(None, 1, 191)
    s = dataclasses.replace(_state((0.0, 0.0, 0.0)), time_s=0.004)
    sp = enc.setpoint(s, Command(6.125, (0.25, -0.1, 0.05)))
    assert sp.time_us == 4000 and sp.controls == (0.25 / 0.5, -0.1 / 0.4, 0.05 / 0.1, 0.5, 0.0, 0.0, 0.0, 0.0)
    msg = setpoint_message(sp, 1, 1)
    parsed = mavutil.mavlink.MAVLink(None).parse_buffer(msg.pack(mav))[0]
    assert parsed.get_type() == "SET_ACTUATOR_CONTROL_TARGET" and parsed.group_mlx == 0
    assert parsed.controls[3] == pytest.approx(0.5) and parsed.time_usec == 4000


def test_idle_setpoints_ask_for_nothing_even_from_a_rotating_vehicle() -> None:
    """Before the control mode and after touchdown: zero thrust and no rotation, in both modes."""
    spinning = dataclasses.replace(_state((0.5, -0.4, 1.2), (0.1, 0.05, 0.3)), time_s=2.5)
    rates = RatesThrustEncoder(M, G, J, 0.42, 0.004)
    sp = rates.idle_setpoint(spinning)
    assert sp.rates_frd_radps == (0.0, 0.0, 0.0) and sp.thrust == 0.0 and sp.time_boot_ms == 2500
    # the same setpoint as the idle command from rest; the measured rates would keep the spin
    assert rates.setpoint(spinning, Command(0.0, (0.0, 0.0, 0.0))).rates_frd_radps != (0.0, 0.0, 0.0)
    torque = ThrustTorqueEncoder(12.25, (0.5, 0.4, 0.1), M * G)
    tsp = torque.idle_setpoint(spinning)
    assert tsp.controls == (0.0,) * 8 and tsp.time_us == 2_500_000
    torque.reset_rate_loop()  # no rate loop to reset: a no-op, like the deadbeat rates encoder's
    rates.reset_rate_loop()
    assert rates.counters.sent == 2 and torque.counters.sent == 1


def test_hold_level_levels_a_tilted_spinning_vehicle() -> None:
    """The fallback's own commands, applied to the rigid body, level it and stop the rotation."""
    dt = 0.004
    fb = HoldLevel(M, G, J, 12.25, (0.5, 0.5, 0.5), dt)
    euler0 = (0.3, -0.2, 1.0)
    body = RigidBody(
        M,
        J,
        G,
        RigidBodyState((0.0, 0.0, -5.0), (0.0, 0.0, 0.0), euler_zyx_to_quat(*euler0), (0.5, -0.3, 0.4)),
    )
    fb.start(VehicleState(0.0, (0.0, 0.0, -5.0), (0.0, 0.0, 0.0), euler0, (0.5, -0.3, 0.4)))
    for _ in range(750):  # 3 s open loop on the dead-reckoned state
        _, cmd = fb.step()
        assert math.isfinite(cmd.thrust_n) and all(abs(t) <= 0.5 for t in cmd.torque_frd_nm)
        body.step(dt, cmd.thrust_n, cmd.torque_frd_nm)
    roll, pitch, _ = quat_to_euler_zyx(body.state.quat_frd_to_ned)
    assert abs(roll) < 0.01 and abs(pitch) < 0.01
    assert max(abs(w) for w in body.state.rates_frd_radps) < 0.01
    # The dead reckoning followed the body.
    predicted = fb.state
    assert predicted is not None
    assert predicted.euler_rad[0] == pytest.approx(roll, abs=5e-3)


def test_plan_phases_join_smoothly_and_land_on_the_ground() -> None:
    ref = PaperSpiral(duration_s=20.0)
    plan = FlightPlan(ref, (0.5, -0.5, 0.0), 0.3, options=PlanOptions())
    assert [s.phase for s in plan.segments] == [
        FlightPhase.TAKEOFF,
        FlightPhase.TRACK,
        FlightPhase.HOLD,
        FlightPhase.HOLD,
        FlightPhase.LAND,
        FlightPhase.LAND,
    ]
    # Continuous position and velocity (to 1e-9) at every join; the track equals the reference.
    for a, b in zip(plan.segments, plan.segments[1:]):
        _, left = plan.sample(b.start_s - 1e-9)
        _, right = plan.sample(b.start_s)
        assert math.dist(left.position_ned_m, right.position_ned_m) < 1e-6
        assert math.dist(left.velocity_ned_mps, right.velocity_ned_mps) < 1e-6
        assert a.end_s == b.start_s
    _, s = plan.sample(plan.track_start_s + 7.5, 100.0)
    r = ref.sample(7.5)
    assert math.dist(s.position_ned_m, r.position_ned_m) < 1e-12
    assert s.time_s == plan.track_start_s + 7.5 + 100.0
    _, start = plan.sample(0.0)
    assert start.position_ned_m == (0.5, -0.5, 0.0) and start.yaw_rad == pytest.approx(0.3)
    phase, end = plan.sample(plan.duration_s + 5.0)
    assert phase is FlightPhase.LAND
    assert end.position_ned_m[2] == pytest.approx(0.1)  # touchdown reference below the ground
    assert end.velocity_ned_mps == (0.0, 0.0, 0.0)
    # No phase asks for much more than max_speed.
    top = max(
        math.hypot(*plan.sample(t * 0.05)[1].velocity_ned_mps) for t in range(int(plan.duration_s / 0.05))
    )
    assert top < 1.2 * PlanOptions().max_speed_mps + 1.0
    with pytest.raises(ValueError):
        PlanOptions(max_speed_mps=0.0)


def test_recovery_transition_starts_at_the_vehicle() -> None:
    ref = PaperSpiral()
    target = ref.sample(10.0)
    tr = recovery_transition((1.0, 2.0, -3.0), (0.1, 0.0, 0.0), 2 * math.pi + 0.1, target, 3.0)
    s0 = tr.sample(0.0)
    assert s0.position_ned_m == (1.0, 2.0, -3.0) and s0.velocity_ned_mps == (0.1, 0.0, 0.0)
    assert abs(s0.yaw_rad - target.yaw_rad) < math.pi  # unwrapped to the target's turn
    s1 = tr.sample(3.0)
    assert math.dist(s1.position_ned_m, target.position_ned_m) < 1e-9
