"""The mode / arming / offboard state machine on its own (pure logic, sim time)."""

from __future__ import annotations

import pytest

from sim_vehicle.mavlink_io import mavlink2
from sim_vehicle.modes import (
    AP_GUIDED,
    AP_GUIDED_NOGPS,
    PX4_MODES,
    Behaviour,
    ModeMachine,
    Profile,
    Timeouts,
    px4_custom_mode,
)

M = mavlink2
OFFBOARD = PX4_MODES["OFFBOARD"].custom_mode


def stream(mm: ModeMachine, t0: float, t1: float, dt: float = 0.004) -> float:
    t = t0
    while t <= t1 + 1e-12:
        mm.note_setpoint(t)
        t += dt
    return t - dt


def test_px4_custom_mode_encoding() -> None:
    assert px4_custom_mode(6) == 0x00060000
    assert PX4_MODES["AUTO.LOITER"].custom_mode == (4 << 16) | (3 << 24)
    assert PX4_MODES["AUTO.LAND"].custom_mode == (4 << 16) | (6 << 24)
    assert PX4_MODES["AUTO.TAKEOFF"].custom_mode == (4 << 16) | (2 << 24)
    assert PX4_MODES["POSCTL"].custom_mode == 3 << 16


def test_offboard_signal_is_a_setpoint_younger_than_com_of_loss_t() -> None:
    """commander offboardCheck.cpp: now < last setpoint + COM_OF_LOSS_T; no minimum duration."""
    mm = ModeMachine(Profile.PX4, Timeouts(offboard_loss_s=1.0))
    assert not mm.offboard_signal(0.0)
    assert mm.request_mode(OFFBOARD, 0.0).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    mm.note_setpoint(5.0)  # one setpoint is enough (MAVSDK: set_*() then offboard.start())
    assert mm.offboard_signal(5.0) and mm.offboard_signal(5.999)
    assert not mm.offboard_signal(6.0)  # strict: age == COM_OF_LOSS_T is lost
    assert mm.request_mode(OFFBOARD, 6.0).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert mm.request_mode(OFFBOARD, 5.5).accepted
    # A slow stream (0.9 s gaps, ~1.1 Hz) stays inside COM_OF_LOSS_T: the signal holds.
    for k in range(1, 6):
        mm.note_setpoint(5.0 + 0.9 * k)
        mm.update(5.0 + 0.9 * k + 0.85, landed=True)
        assert mm.mode.name == "OFFBOARD"
    mm.timeouts.offboard_loss_s = 0.5  # COM_OF_LOSS_T changed: the same gap is now a loss
    assert not mm.offboard_signal(9.5 + 0.6)


def test_prearm_check_follows_the_arming_checks() -> None:
    mm = ModeMachine(Profile.PX4)
    assert mm.prearm_ok(landed=True, t_s=0.0)  # AUTO.LOITER on the ground
    assert mm.request_land().accepted
    assert not mm.prearm_ok(landed=True, t_s=0.0)  # AUTO.LAND prevents arming
    mm.note_setpoint(1.0)
    assert mm.request_mode(OFFBOARD, 1.0).accepted
    assert mm.prearm_ok(landed=True, t_s=1.5) and not mm.prearm_ok(landed=True, t_s=2.0)
    assert not mm.prearm_ok(landed=False, t_s=1.5)


def test_offboard_loss_failsafe_hold_then_land_then_disarm() -> None:
    mm = ModeMachine(Profile.PX4, Timeouts(offboard_loss_s=1.0, failsafe_hold_s=2.0, disarm_after_land_s=0.5))
    t = stream(mm, 0.0, 1.2)
    assert mm.request_mode(OFFBOARD, t).accepted
    assert mm.request_arm(1.0, False, True, t).accepted
    assert mm.behaviour(t) is Behaviour.SETPOINT and mm.system_status == M.MAV_STATE_ACTIVE
    mm.update(t + 0.999, landed=False)
    assert mm.mode.name == "OFFBOARD"  # within COM_OF_LOSS_T
    mm.update(t + 1.01, landed=False)
    assert mm.mode.name == "AUTO.LOITER" and mm.failsafe and mm.system_status == M.MAV_STATE_CRITICAL
    assert mm.behaviour(t + 1.01) is Behaviour.HOLD
    # Setpoints coming back do not restore OFFBOARD.
    stream(mm, t + 1.1, t + 2.0)
    mm.update(t + 2.0, landed=False)
    assert mm.mode.name == "AUTO.LOITER"
    mm.update(t + 3.02, landed=False)
    assert mm.mode.name == "AUTO.LAND" and mm.behaviour(t + 3.02) is Behaviour.LAND
    mm.update(t + 5.0, landed=True)
    assert mm.armed
    mm.update(t + 5.5, landed=True)
    assert not mm.armed and not mm.failsafe and mm.system_status == M.MAV_STATE_STANDBY
    assert [e.split(":")[0] for e in mm.events] == [
        "mode OFFBOARD",
        "armed",
        "mode AUTO.LOITER",
        "mode AUTO.LAND",
        "disarmed",
        "mode AUTO.LOITER",  # after disarm: OFFBOARD (asked for) has no signal
    ]


def test_px4_refusals() -> None:
    mm = ModeMachine(Profile.PX4)
    assert mm.request_mode(OFFBOARD, 0.0).result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert mm.request_mode(px4_custom_mode(1), 0.0).result == M.MAV_RESULT_DENIED
    assert mm.request_mode(px4_custom_mode(4, 4), 0.0).result == M.MAV_RESULT_UNSUPPORTED
    temp = M.MAV_RESULT_TEMPORARILY_REJECTED  # Commander: a refused arm / disarm
    assert mm.request_arm(2.0, False, True, 0.0).result == M.MAV_RESULT_DENIED
    assert mm.request_arm(1.0, False, False, 0.0).result == temp  # in the air
    assert mm.request_arm(1.0, True, False, 0.0).accepted  # forced
    assert mm.request_arm(0.0, False, False, 0.0).result == temp  # disarm in the air
    assert mm.request_arm(0.0, True, False, 0.0).accepted
    assert mm.request_land().accepted
    assert mm.request_arm(1.0, False, True, 0.0).result == temp  # AUTO.LAND


def test_px4_takeoff_disarmed_and_the_mode_after_disarm() -> None:
    mm = ModeMachine(Profile.PX4)
    assert mm.request_takeoff().accepted  # disarmed: only the mode changes
    assert mm.mode.name == "AUTO.TAKEOFF" and mm.behaviour(0.0) is Behaviour.IDLE
    assert mm.request_arm(1.0, False, True, 0.0).accepted
    assert mm.behaviour(0.0) is Behaviour.TAKEOFF
    mm.takeoff_done()
    assert mm.request_land().accepted
    mm.update(1.0, landed=True)
    mm.update(3.5, landed=True)  # COM_DISARM_LAND 2 s
    assert not mm.armed and mm.mode.name == "AUTO.LOITER"  # takeoff is never restored
    mm.note_setpoint(4.0)
    assert mm.request_mode(OFFBOARD, 4.0).accepted
    assert mm.request_arm(1.0, False, True, 4.0).accepted
    assert mm.request_arm(0.0, False, True, 4.5).accepted
    assert mm.mode.name == "OFFBOARD"  # the user's mode, its signal still live
    assert mm.request_arm(1.0, False, True, 4.6).accepted
    assert mm.request_arm(0.0, False, True, 5.5).accepted
    assert mm.mode.name == "AUTO.LOITER"  # OFFBOARD without a signal cannot run


def test_px4_takeoff_goes_to_loiter_when_done() -> None:
    mm = ModeMachine(Profile.PX4)
    assert mm.request_arm(1.0, False, True, 0.0).accepted
    assert mm.request_takeoff().accepted
    assert mm.mode.name == "AUTO.TAKEOFF" and mm.behaviour(0.0) is Behaviour.TAKEOFF
    assert mm.landed_state(False, 0.0) == M.MAV_LANDED_STATE_TAKEOFF
    mm.takeoff_done()
    assert mm.mode.name == "AUTO.LOITER" and mm.behaviour(0.0) is Behaviour.HOLD


@pytest.mark.parametrize(
    "mode, idle_behaviour", [(AP_GUIDED, Behaviour.HOLD), (AP_GUIDED_NOGPS, Behaviour.LEVEL_HOLD)]
)
def test_ardupilot_guided_timeout_levels_and_resumes(mode: int, idle_behaviour: Behaviour) -> None:
    mm = ModeMachine(Profile.ARDUPILOT, Timeouts(guided_timeout_s=3.0))
    assert mm.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and mm.custom_mode == 0
    assert mm.request_mode(mode, 0.0).accepted and mm.custom_mode == mode
    assert mm.request_arm(1.0, False, True, 0.0).accepted
    assert mm.behaviour(0.0) is idle_behaviour  # no attitude target yet
    mm.note_setpoint(1.0)
    assert mm.behaviour(1.0) is Behaviour.SETPOINT
    assert mm.behaviour(4.0) is Behaviour.SETPOINT
    assert mm.behaviour(4.01) is Behaviour.LEVEL_HOLD
    mm.update(10.0, landed=False)
    assert mm.custom_mode == mode and mm.armed  # the mode does not change
    mm.note_setpoint(10.0)
    assert mm.behaviour(10.0) is Behaviour.SETPOINT


def test_ardupilot_refusals_answer_failed_and_takeoff_needs_guided() -> None:
    mm = ModeMachine(Profile.ARDUPILOT)
    assert mm.request_mode(99, 0.0).result == M.MAV_RESULT_UNSUPPORTED
    assert mm.request_mode(9, 0.0).accepted  # LAND
    assert mm.request_arm(1.0, False, True, 0.0).result == M.MAV_RESULT_FAILED
    assert mm.request_mode(5, 0.0).accepted  # LOITER
    assert mm.request_arm(1.0, False, True, 0.0).accepted
    assert mm.request_takeoff().result == M.MAV_RESULT_FAILED
    assert mm.request_mode(AP_GUIDED, 0.0).accepted
    assert mm.request_takeoff().accepted and mm.behaviour(0.0) is Behaviour.TAKEOFF
    mm.note_setpoint(0.5)  # an attitude target takes over from the takeoff
    assert mm.behaviour(0.5) is Behaviour.SETPOINT
