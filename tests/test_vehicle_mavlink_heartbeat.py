"""HEARTBEAT base_mode as each impersonated autopilot sends it.

ArduCopter (ArduCopter/GCS_Mavlink.cpp, GCS_MAVLINK_Copter::base_mode): STABILIZE_ENABLED and
MANUAL_INPUT_ENABLED always, GUIDED_ENABLED in GUIDED/LOITER/BRAKE (not GUIDED_NOGPS),
CUSTOM_MODE_ENABLED, SAFETY_ARMED when armed. PX4 profile (src/modules/mavlink/streams/HEARTBEAT.hpp):
CUSTOM_MODE_ENABLED, plus SAFETY_ARMED when armed.
"""

from __future__ import annotations

from sim_vehicle.mavlink_io import mavlink2
from sim_vehicle.modes import AP_GUIDED, AP_GUIDED_NOGPS, AP_LOITER, PX4_MODES, ModeMachine, Profile

M = mavlink2
CUSTOM = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED
AP_BASE = CUSTOM | M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED


def test_ardupilot_base_mode_flags() -> None:
    mm = ModeMachine(Profile.ARDUPILOT)
    assert mm.base_mode == AP_BASE == 81  # STABILIZE, disarmed: what ArduCopter sends
    assert mm.request_mode(AP_GUIDED, 0.0).accepted
    assert mm.base_mode == AP_BASE | M.MAV_MODE_FLAG_GUIDED_ENABLED
    assert mm.request_arm(1.0, False, True, 0.0).accepted
    assert mm.base_mode == AP_BASE | M.MAV_MODE_FLAG_GUIDED_ENABLED | ARMED == 217
    assert mm.request_mode(AP_GUIDED_NOGPS, 0.1).accepted
    assert mm.base_mode == AP_BASE | ARMED
    assert mm.request_mode(AP_LOITER, 0.2).accepted
    assert mm.base_mode & M.MAV_MODE_FLAG_GUIDED_ENABLED


def test_px4_base_mode_is_custom_plus_armed() -> None:
    mm = ModeMachine(Profile.PX4)
    assert mm.base_mode == CUSTOM
    assert mm.custom_mode == PX4_MODES["AUTO.LOITER"].custom_mode
    assert mm.request_arm(1.0, False, True, 0.0).accepted
    assert mm.base_mode == CUSTOM | ARMED
