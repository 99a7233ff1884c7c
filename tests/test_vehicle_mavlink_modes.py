"""Modes, arming, the offboard handshake with its refusals, takeoff/land, failsafe, ArduPilot profile."""

from __future__ import annotations

import math
import time

import pytest
from support.vehicle_process import PX4_LAND, PX4_LOITER, PX4_OFFBOARD, PX4_TAKEOFF, Lockstep, M

ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED


def heartbeat(client, cond=None, timeout_s: float = 3.0):
    return client.wait("HEARTBEAT", timeout_s, cond=cond)


def test_offboard_needs_a_setpoint_younger_than_com_of_loss_t(vehicle) -> None:
    """PX4 (commander offboardCheck.cpp): OFFBOARD while the last setpoint is younger than
    COM_OF_LOSS_T; one setpoint right before the switch suffices (MAVSDK's example order)."""
    _, client = vehicle("--lockstep")
    ls = Lockstep(client)
    ls.start()
    assert client.set_mode_px4(PX4_OFFBOARD) == M.MAV_RESULT_TEMPORARILY_REJECTED
    ls.run(1)  # one setpoint
    assert client.set_mode_px4(PX4_OFFBOARD) == M.MAV_RESULT_ACCEPTED
    assert client.set_mode_px4(PX4_LOITER) == M.MAV_RESULT_ACCEPTED
    # Refused (NaN) setpoints advance lockstep time but are no proof of life: 1.0 s after the
    # last good one the signal is gone.
    for _ in range(249):
        ls.actuator(math.nan, 0, 0, 0)
    assert client.set_mode_px4(PX4_OFFBOARD) == M.MAV_RESULT_TEMPORARILY_REJECTED
    ls.run(1)
    assert client.set_mode_px4(PX4_OFFBOARD) == M.MAV_RESULT_ACCEPTED
    assert client.heartbeat_now().custom_mode == PX4_OFFBOARD
    assert client.arm() == M.MAV_RESULT_ACCEPTED
    hb = client.heartbeat_now()
    assert hb.base_mode & ARMED and hb.system_status == M.MAV_STATE_ACTIVE
    # Arming twice is fine; the RC-only and unknown modes are refused.
    assert client.arm() == M.MAV_RESULT_ACCEPTED
    assert client.set_mode_px4(1 << 16) == M.MAV_RESULT_DENIED  # MANUAL needs a remote control
    assert client.set_mode_px4((4 << 16) | (4 << 24)) == M.MAV_RESULT_UNSUPPORTED  # AUTO.MISSION
    ack = client.command(M.MAV_CMD_DO_SET_MODE, 0, 6, 0)  # no custom-mode flag
    assert ack.result == M.MAV_RESULT_UNSUPPORTED
    ack = client.command(M.MAV_CMD_DO_SET_MODE, math.nan, 6, 0)
    assert ack.result == M.MAV_RESULT_DENIED
    assert client.heartbeat_now().custom_mode == PX4_OFFBOARD


def test_arming_refusals_and_force(vehicle) -> None:
    _proc, client = vehicle("--lockstep")
    ls = Lockstep(client)
    ls.start()
    assert client.arm() == M.MAV_RESULT_ACCEPTED  # AUTO.LOITER on the ground: armable
    assert client.arm(False) == M.MAV_RESULT_ACCEPTED
    assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 2.0).result == M.MAV_RESULT_DENIED
    assert client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, math.nan).result == M.MAV_RESULT_DENIED
    assert client.set_mode_px4(PX4_LAND) == M.MAV_RESULT_ACCEPTED
    # Commander answers a refused arm TEMPORARILY_REJECTED (AUTO.LAND prevents arming).
    assert client.arm() == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert client.arm(force=True) == M.MAV_RESULT_ACCEPTED
    assert client.arm(False, force=True) == M.MAV_RESULT_ACCEPTED
    # Disarmed, the vehicle went back to the last user mode that allows arming (AUTO.LOITER).
    assert client.heartbeat_now().custom_mode == PX4_LOITER
    # NAV_TAKEOFF disarmed only selects AUTO.TAKEOFF (PX4 Commander.cpp); nothing flies.
    assert client.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, math.nan).result == M.MAV_RESULT_ACCEPTED
    assert client.heartbeat_now().custom_mode == PX4_TAKEOFF
    assert ls.run(50)[-1][1].z == 0.0
    # In the air: disarm refused without force.
    assert client.set_mode_px4(PX4_LOITER) == M.MAV_RESULT_ACCEPTED
    ls.run(260)
    assert client.set_mode_px4(PX4_OFFBOARD) == M.MAV_RESULT_ACCEPTED
    assert client.arm() == M.MAV_RESULT_ACCEPTED
    _, lpn = ls.run(150, throttle=0.7)[-1]
    assert lpn.z < -0.5
    assert client.arm(False) == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert client.heartbeat_now().base_mode & ARMED
    assert client.arm(False, force=True) == M.MAV_RESULT_ACCEPTED
    hb = client.heartbeat_now()
    assert not hb.base_mode & ARMED and hb.system_status == M.MAV_STATE_STANDBY
    # Disarmed in the air: it falls (zero thrust) and comes to rest on the ground.
    groups = ls.run(400, throttle=0.7)
    assert groups[-1][1].z == 0.0
    texts = [m.text for m in client.log if m.get_type() == "STATUSTEXT"]
    assert any("not landed" in t for t in texts) and any("AUTO.LAND" in t for t in texts)


def test_arming_in_offboard_needs_a_live_stream(vehicle) -> None:
    _, client = vehicle("--lockstep")
    ls = Lockstep(client)
    ls.start()
    ls.run(1)
    assert client.set_mode_px4(PX4_OFFBOARD) == M.MAV_RESULT_ACCEPTED
    assert client.set_param("COM_OF_LOSS_T", 2.0).param_value == 2.0
    # Refused (NaN) setpoints advance lockstep time but are no proof of life: after 1.0 s the
    # signal still holds (COM_OF_LOSS_T 2 s), arming is fine; disarm again.
    for _ in range(250):
        ls.actuator(math.nan, 0, 0, 0)
    assert client.arm() == M.MAV_RESULT_ACCEPTED
    assert client.arm(False) == M.MAV_RESULT_ACCEPTED
    # COM_OF_LOSS_T back to 1 s: the same 1 s-old setpoint is a lost signal, arming refused
    # (OFFBOARD's mode requirement), and the vehicle leaves OFFBOARD (disarmed: no failsafe land).
    assert client.set_param("COM_OF_LOSS_T", 1.0).param_value == 1.0
    assert client.arm() == M.MAV_RESULT_TEMPORARILY_REJECTED
    for _ in range(2):
        ls.actuator(math.inf, 0, 0, 0)
    hb = client.heartbeat_now()
    assert hb.custom_mode == PX4_LOITER and hb.system_status == M.MAV_STATE_STANDBY


def test_set_mode_message_and_command_int(vehicle) -> None:
    _, client = vehicle()
    client.hello()
    client.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_LAND)
    ack = client.wait("COMMAND_ACK", cond=lambda m: m.command == M.MAV_CMD_DO_SET_MODE)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert client.heartbeat_now().custom_mode == PX4_LAND
    ack = client.command_int(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3, 0)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert client.heartbeat_now().custom_mode == 3 << 16
    client.mav.set_mode_send(5, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_LAND)  # another system
    assert not any(m.get_type() == "COMMAND_ACK" for m in client.collect(0.3))


def test_takeoff_hold_and_land_then_disarm(vehicle) -> None:
    _, client = vehicle("--lockstep")
    ls = Lockstep(client)
    ls.start()
    assert client.set_param("MIS_TAKEOFF_ALT", 1.5).param_value == 1.5
    assert client.set_param("COM_DISARM_LAND", 0.5).param_value == 0.5
    assert client.set_param("MPC_TKO_SPEED", 3.0).param_value == 3.0
    assert client.arm() == M.MAV_RESULT_ACCEPTED
    ack = client.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert client.heartbeat_now().custom_mode == PX4_TAKEOFF
    modes = []
    for _ in range(1000):
        n = len(ls.received)
        _, lpn = ls.actuator(0, 0, 0, 0)  # setpoints only drive time here (not in OFFBOARD)
        if any(m.get_type() == "STATUSTEXT" and "takeoff complete" in m.text for m in ls.received[n:]):
            break
    assert client.heartbeat_now().custom_mode == PX4_LOITER
    assert abs(lpn.z + 1.5) < 0.1
    hold = ls.run(300)
    assert max(abs(g[1].z + 1.5) for g in hold[150:]) < 0.05
    assert max(abs(g[1].x) + abs(g[1].y) for g in hold) < 0.01
    assert client.command(M.MAV_CMD_NAV_LAND).result == M.MAV_RESULT_ACCEPTED
    for _ in range(2000):
        n = len(ls.received)
        ls.actuator(0, 0, 0, 0)
        modes = [m for m in ls.received[n:] if m.get_type() == "STATUSTEXT" and "disarmed" in m.text]
        if modes:
            break
    assert modes and "landed" in modes[0].text
    hb = client.heartbeat_now()
    # PX4 UserModeIntention::onDisarm: back to the last mode asked for that allows arming
    # (AUTO.LOITER, the boot mode: AUTO.TAKEOFF does not count), so it can be armed again.
    assert not hb.base_mode & ARMED and hb.custom_mode == PX4_LOITER
    assert client.arm() == M.MAV_RESULT_ACCEPTED
    assert client.arm(False) == M.MAV_RESULT_ACCEPTED
    assert ls.t_ms is not None and lpn is not None
    _, lpn = ls.actuator(0, 0, 0, 0)
    assert lpn.z == 0.0
    states = [m.landed_state for m in ls.received if m.get_type() == "EXTENDED_SYS_STATE"]
    for s in (M.MAV_LANDED_STATE_IN_AIR, M.MAV_LANDED_STATE_LANDING, M.MAV_LANDED_STATE_ON_GROUND):
        assert s in states


@pytest.mark.slow
def test_failsafe_on_setpoint_loss_hold_land_disarm(vehicle) -> None:
    _, client = vehicle()
    client.hello()
    for name, value in (("COM_OF_LOSS_T", 0.3), ("UCF_FS_HOLD_T", 1.0), ("COM_DISARM_LAND", 0.3)):
        assert client.set_param(name, value).param_value == pytest.approx(value)
    assert client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 100_000).result == M.MAV_RESULT_ACCEPTED
    hover = client.param("MPC_THR_HOVER").param_value
    client.stream_actuator_for(1.2, throttle=0.0)
    assert client.set_mode_px4(PX4_OFFBOARD) == M.MAV_RESULT_ACCEPTED
    assert client.arm() == M.MAV_RESULT_ACCEPTED
    client.stream_actuator_for(0.8, throttle=0.6)
    client.stream_actuator_for(0.4, throttle=hover)
    client.log.clear()
    t_stop = time.monotonic()
    seq: list[tuple[int, int, bool]] = []
    while time.monotonic() - t_stop < 12.0:
        m = client.recv(0.1)
        if m is not None and m.get_type() == "HEARTBEAT":
            key = (m.custom_mode, m.system_status, bool(m.base_mode & ARMED))
            if not seq or seq[-1] != key:
                seq.append(key)
            if not key[2]:
                break
    assert seq[0] == (PX4_OFFBOARD, M.MAV_STATE_ACTIVE, True)
    assert (PX4_LOITER, M.MAV_STATE_CRITICAL, True) in seq
    assert (PX4_LAND, M.MAV_STATE_CRITICAL, True) in seq
    # Disarmed after the failsafe landing: OFFBOARD (the mode asked for) has no signal, so AUTO.LOITER.
    assert seq[-1] == (PX4_LOITER, M.MAV_STATE_STANDBY, False), seq
    assert seq.index((PX4_LOITER, M.MAV_STATE_CRITICAL, True)) < seq.index(
        (PX4_LAND, M.MAV_STATE_CRITICAL, True)
    )
    lpn = client.wait("LOCAL_POSITION_NED")
    assert lpn.z == 0.0
    texts = [m.text for m in client.log if m.get_type() == "STATUSTEXT"]
    assert any("setpoints lost" in t for t in texts) and any("failsafe land" in t for t in texts)


def test_ardupilot_profile_modes_and_params(vehicle) -> None:
    _, client = vehicle("--autopilot", "ardupilot")
    hb = client.hello()
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.custom_mode == 0
    for mode in (4, 20, 5, 9):
        ack = client.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)
        assert ack.result == M.MAV_RESULT_ACCEPTED
        assert client.heartbeat_now().custom_mode == mode
    assert client.arm() == M.MAV_RESULT_FAILED  # LAND is not armable (ArduPilot answers FAILED)
    ack = client.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 99)
    assert ack.result == M.MAV_RESULT_UNSUPPORTED
    client.mav.set_mode_send(1, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4)
    ack = client.wait("COMMAND_ACK", cond=lambda m: m.command == M.MAVLINK_MSG_ID_SET_MODE)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert client.arm() == M.MAV_RESULT_ACCEPTED
    assert client.param("GUID_TIMEOUT").param_value == 3.0
    assert client.param("MOT_THST_HOVER").param_value == client.param("MPC_THR_HOVER").param_value
    client.mav.param_request_read_send(1, 1, b"COM_OF_LOSS_T", -1)
    assert client.wait("STATUSTEXT", cond=lambda m: "COM_OF_LOSS_T" in m.text)


def test_ardupilot_rates_need_all_three_or_none(vehicle) -> None:
    proc, client = vehicle(
        "--autopilot", "ardupilot", "--lockstep", "--param", "GUID_OPTIONS=8", "--rate-loop", "ideal"
    )
    ls = Lockstep(client)
    ls.start()
    assert client.command(M.MAV_CMD_DO_SET_MODE, 1, 20).result == M.MAV_RESULT_ACCEPTED
    assert client.arm() == M.MAV_RESULT_ACCEPTED
    for _ in range(100):
        ls.step(lambda: client.rates(0.0, 0.0, 0.0, 0.6))
    for _ in range(20):  # roll rate only (pitch, yaw ignored): guided re-initialised (levels)
        att, _ = ls.step(lambda: client.rates(0.5, 0.0, 0.0, 0.6, type_mask=128 | 2 | 4))
    assert abs(att.rollspeed) < 1e-3
    for _ in range(3):
        att, _ = ls.step(lambda: client.rates(0.5, 0.0, 0.0, 0.6))
    assert abs(att.rollspeed - 0.5) < 1e-3
    proc.stop()
    assert proc.stats()["invalid_setpoints"] == 20


@pytest.mark.slow
def test_ardupilot_guided_timeout_levels_and_holds(vehicle) -> None:
    _, client = vehicle("--autopilot", "ardupilot", "--param", "GUID_OPTIONS=8")
    client.hello()
    assert client.set_param("GUID_TIMEOUT", 0.3).param_value == pytest.approx(0.3)
    assert client.command(M.MAV_CMD_DO_SET_MODE, 1, 20).result == M.MAV_RESULT_ACCEPTED
    assert client.arm() == M.MAV_RESULT_ACCEPTED
    end = time.monotonic() + 1.0
    while time.monotonic() < end:  # climb while rolling
        client.rates(0.4 if time.monotonic() > end - 0.3 else 0.0, 0.0, 0.0, 0.62)
        client.collect(0.02)
    att = client.wait("ATTITUDE")
    assert abs(att.roll) > 0.05
    client.collect(2.5)  # no setpoints: level and hold altitude
    att = client.wait("ATTITUDE")
    lpn = client.wait("LOCAL_POSITION_NED")
    hb = heartbeat(client)
    assert hb.custom_mode == 20 and hb.base_mode & ARMED
    assert abs(att.roll) < 0.03 and abs(att.pitch) < 0.03
    assert lpn.z < -0.3 and abs(lpn.vz) < 0.2
