"""Vehicle services over real UDP: heartbeat, AUTOPILOT_VERSION, params, commands, streams, TIMESYNC."""

from __future__ import annotations

import itertools
import math
import struct
import time

import pytest
from support.vehicle_process import PX4_LOITER, Lockstep, M, decoded

from sim_vehicle.config import VehicleConfig


def f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def test_heartbeat_content(vehicle) -> None:
    _, client = vehicle()
    hb = client.hello()
    assert hb.type == M.MAV_TYPE_QUADROTOR and hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.base_mode == M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED  # disarmed
    assert hb.custom_mode == PX4_LOITER and hb.system_status == M.MAV_STATE_STANDBY
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert hb.get_header().mlen > 0 and hb._msgbuf[0] == 0xFD  # MAVLink 2
    assert hb.mavlink_version == 3


@pytest.mark.slow
def test_heartbeat_rate_is_one_hertz(vehicle) -> None:
    _, client = vehicle()
    client.hello()
    t = []
    deadline = time.monotonic() + 3.5
    while time.monotonic() < deadline and len(t) < 3:
        client.wait("HEARTBEAT", 2.0)
        t.append(time.monotonic())
    assert len(t) == 3 and all(0.6 < b - a < 1.4 for a, b in itertools.pairwise(t))


def test_autopilot_version_identifies_the_bundled_vehicle(vehicle) -> None:
    _, client = vehicle()
    client.hello()
    ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack.result == M.MAV_RESULT_ACCEPTED and ack.target_system == 255 and ack.target_component == 190
    av = client.wait("AUTOPILOT_VERSION")
    assert av.vendor_id == 0x5543 and av.product_id == 0x4653
    for bit in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET, 1024):
        assert av.capabilities & bit
    # COMMAND_INT works the same; so does the legacy capabilities request.
    assert client.command_int(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == 0
    client.wait("AUTOPILOT_VERSION")
    assert client.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1).result == M.MAV_RESULT_ACCEPTED
    client.wait("AUTOPILOT_VERSION")


def test_param_list_read_and_values_match_the_config(vehicle) -> None:
    _, client = vehicle()
    client.hello()
    client.mav.param_request_list_send(1, 1)
    got: dict[str, M.MAVLink_message] = {}
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        m = client.recv(0.2)
        if m is not None and m.get_type() == "PARAM_VALUE":
            got[m.param_id] = m
            if len(got) == m.param_count:
                break
    count = next(iter(got.values())).param_count
    assert len(got) == count and sorted(m.param_index for m in got.values()) == list(range(count))
    # Types as PX4 declares them; integers byte-wise in param_value (PARAM_ENCODE_BYTEWISE).
    ints = {"MAV_SYS_ID", "SIM_LOCKSTEP", "BAT1_N_CELLS"}
    assert {k for k, m in got.items() if m.param_type == M.MAV_PARAM_TYPE_INT32} == ints
    assert all(m.param_type == M.MAV_PARAM_TYPE_REAL32 for k, m in got.items() if k not in ints)
    assert got["MAV_SYS_ID"].param_value == struct.unpack("<f", struct.pack("<i", 1))[0]
    cfg = VehicleConfig()
    v = {k: decoded(m) for k, m in got.items()}
    assert v["MAV_SYS_ID"] == 1.0 and v["BAT1_N_CELLS"] == 3.0
    assert v["UCF_THR_MAX"] == f32(cfg.max_thrust_n)
    assert (v["UCF_TRQ_MAX_X"], v["UCF_TRQ_MAX_Y"], v["UCF_TRQ_MAX_Z"]) == tuple(
        f32(t) for t in cfg.max_torque_nm
    )
    assert v["UCF_MASS"] == f32(0.625) and v["UCF_GRAVITY"] == f32(9.8)
    assert (v["UCF_IXX"], v["UCF_IYY"], v["UCF_IZZ"]) == (f32(0.0019005), f32(0.0019536), f32(0.0036894))
    assert v["MPC_THR_HOVER"] == f32(cfg.hover_throttle)
    assert v["COM_OF_LOSS_T"] == 1.0 and v["SIM_LOCKSTEP"] == 0.0 and v["SIM_CTRL_RATE"] == 250.0
    # Read by index gives the same parameter.
    idx = got["UCF_MASS"].param_index
    client.mav.param_request_read_send(1, 1, b"", idx)
    m = client.wait("PARAM_VALUE", cond=lambda m: m.param_index == idx)
    assert m.param_id == "UCF_MASS" and m.param_value == v["UCF_MASS"]


def test_param_set_accepts_writable_refuses_read_only_nonfinite_range_unknown(vehicle) -> None:
    proc, client = vehicle()
    client.hello()
    assert client.set_param("COM_OF_LOSS_T", 2.5).param_value == 2.5
    assert client.param("COM_OF_LOSS_T").param_value == 2.5
    mass = client.param("UCF_MASS").param_value
    assert client.set_param("UCF_MASS", 3.0).param_value == mass  # read-only: unchanged echo
    assert client.set_param("COM_OF_LOSS_T", math.nan).param_value == 2.5
    assert client.set_param("COM_OF_LOSS_T", math.inf).param_value == 2.5
    assert client.set_param("COM_OF_LOSS_T", -4.0).param_value == 2.5  # out of range
    client.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, M.MAV_PARAM_TYPE_REAL32)
    st = client.wait("STATUSTEXT", cond=lambda m: "NO_SUCH_PARAM" in m.text)
    assert "unknown parameter" in st.text
    assert not any(
        m.get_type() == "PARAM_VALUE" and m.param_id == "NO_SUCH_PARAM" for m in client.collect(0.3)
    )
    assert proc.stop() == 0
    s = proc.stats()
    assert s["params_refused"] == 4 and s["params_unknown"] == 1 and s["counters"]["non_finite_refused"] == 2


def test_unknown_command_unsupported_and_wrong_target_ignored(vehicle) -> None:
    proc, client = vehicle()
    client.hello()
    assert client.command(31999, 1, 2, 3).result == M.MAV_RESULT_UNSUPPORTED
    # Broadcast target (0, 0) is for us.
    ack = client.command(
        M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, target_system=0, target_component=0
    )
    assert ack.result == M.MAV_RESULT_ACCEPTED
    # Another system or component: ignored (no ACK), counted.
    for ts, tc in ((7, 1), (1, 42)):
        client.mav.command_long_send(ts, tc, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    client.mav.param_set_send(9, 1, b"COM_OF_LOSS_T", 5.0, M.MAV_PARAM_TYPE_REAL32)
    client.actuator(0, 0, 0, 0.5, target_system=3)
    msgs = client.collect(0.5)
    assert not any(m.get_type() == "COMMAND_ACK" for m in msgs)
    assert client.param("COM_OF_LOSS_T").param_value == 1.0
    hb = client.wait("HEARTBEAT")
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert proc.stop() == 0
    s = proc.stats()
    assert s["counters"]["wrong_target"] == 4 and s["commands_unsupported"] == 1


def test_set_message_interval_changes_the_rate_in_sim_time(vehicle) -> None:
    _, client = vehicle("--lockstep")
    ls = Lockstep(client)
    ls.start()

    def count(mtype: str, periods: int = 250) -> int:
        ls.run(1)  # a changed stream fires at once; count a whole window after that
        ls.received.clear()
        ls.run(periods)
        return sum(m.get_type() == mtype for m in ls.received)

    assert count("ATTITUDE_QUATERNION") == 50  # 1 s of sim time at the default 50 Hz
    assert client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 31, 100_000).result == M.MAV_RESULT_ACCEPTED
    assert count("ATTITUDE_QUATERNION") == 10
    assert client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 31, 8_000).result == M.MAV_RESULT_ACCEPTED
    assert count("ATTITUDE_QUATERNION") == 125
    assert client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 31, -1).result == M.MAV_RESULT_ACCEPTED
    assert count("ATTITUDE_QUATERNION") == 0
    assert client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 245, 0).result == M.MAV_RESULT_ACCEPTED
    assert count("EXTENDED_SYS_STATE") == 5  # default 5 Hz
    # ATTITUDE defines the lockstep period: it cannot be switched off.
    ack = client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
    assert ack.result == M.MAV_RESULT_DENIED


@pytest.mark.slow
def test_set_message_interval_changes_the_measured_rate(vehicle) -> None:
    _, client = vehicle()
    client.hello()

    def rate(mtype: str, seconds: float = 1.5) -> float:
        msgs = [m for m in client.collect(seconds) if m.get_type() == mtype]
        if len(msgs) < 2:
            return 0.0
        t = [m.time_boot_ms for m in msgs]
        return (len(t) - 1) / ((t[-1] - t[0]) * 1e-3)

    t_wall = time.monotonic()
    assert 80.0 < rate("ATTITUDE") < 120.0  # PX4 onboard default, 100 Hz
    att = [m for m in client.log if m.get_type() == "ATTITUDE"]
    sim_s = (att[-1].time_boot_ms - att[0].time_boot_ms) * 1e-3
    assert 0.8 * (time.monotonic() - t_wall) < sim_s < 1.1 * (time.monotonic() - t_wall)  # real time
    ack = client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 50_000)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert 17.0 < rate("ATTITUDE") < 23.0
    client.mav.command_long_send(
        1, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE, 0, 0, 0, 0, 0, 0
    )
    mi = client.wait("MESSAGE_INTERVAL")
    assert mi.message_id == M.MAVLINK_MSG_ID_ATTITUDE and mi.interval_us == 50_000
    assert client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1).result == 0
    assert rate("ATTITUDE", 0.5) == 0.0
    assert client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 0).result == 0
    client.mav.command_long_send(
        1, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_ATTITUDE, 0, 0, 0, 0, 0, 0
    )
    assert client.wait("MESSAGE_INTERVAL").interval_us == 10_000
    # Refusals: a stream the vehicle does not have, an interval below 1 ms.
    assert client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000).result == M.MAV_RESULT_UNSUPPORTED
    ack = client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 10)
    assert ack.result == M.MAV_RESULT_DENIED


def test_all_streams_flow_and_global_position_is_home(vehicle) -> None:
    _, client = vehicle("--lockstep")
    ls = Lockstep(client)
    ls.start()
    ls.run(520)  # 2.08 s of sim time: HOME_POSITION (0.5 Hz) is in
    msgs = ls.received
    types = {m.get_type() for m in msgs}
    for t in (
        "ATTITUDE",
        "ATTITUDE_QUATERNION",
        "LOCAL_POSITION_NED",
        "HIGHRES_IMU",
        "SYS_STATUS",
        "EXTENDED_SYS_STATE",
        "GPS_RAW_INT",
        "GLOBAL_POSITION_INT",
        "HOME_POSITION",
        "ACTUATOR_OUTPUT_STATUS",
        "ATTITUDE_TARGET",
    ):
        assert t in types, t
    gp = next(m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT")
    assert (gp.lat, gp.lon, gp.alt, gp.relative_alt) == (473977420, 85455940, 488000, 0)
    home = next(m for m in msgs if m.get_type() == "HOME_POSITION")
    assert (home.latitude, home.longitude, home.altitude) == (473977420, 85455940, 488000)
    gps = next(m for m in msgs if m.get_type() == "GPS_RAW_INT")
    assert gps.fix_type == M.GPS_FIX_TYPE_3D_FIX and gps.satellites_visible > 5
    ess = next(m for m in msgs if m.get_type() == "EXTENDED_SYS_STATE")
    assert ess.landed_state == M.MAV_LANDED_STATE_ON_GROUND
    imu = next(m for m in msgs if m.get_type() == "HIGHRES_IMU")
    assert abs(imu.zacc + 9.8) < 1e-5 and abs(imu.xacc) < 1e-6


def test_timesync_answered_with_vehicle_clock_and_missions_are_empty(vehicle) -> None:
    _, client = vehicle()
    client.hello()
    client.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    mc = client.wait("MISSION_COUNT")
    assert mc.count == 0 and mc.target_system == 255 and mc.mission_type == M.MAV_MISSION_TYPE_MISSION
    client.mav.timesync_send(0, 123456789)
    ts = client.wait("TIMESYNC", cond=lambda m: m.ts1 == 123456789)
    assert ts.tc1 > 0
    att = client.wait("ATTITUDE")
    assert abs(ts.tc1 * 1e-6 - att.time_boot_ms) < 2000  # vehicle boot clock, ns
