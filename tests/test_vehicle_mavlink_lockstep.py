"""Lockstep vehicle over real UDP: telemetry consistent with the physics, timing rules, determinism."""

from __future__ import annotations

import math
import struct
import time

import pytest
from support.vehicle_process import Lockstep, M

from ucfas_mav.core.frames import quat_rotate


def f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def params(client, *names: str) -> dict[str, float]:
    return {n: client.value(n) for n in names}


def test_time_stands_still_until_first_setpoint(vehicle) -> None:
    proc, client = vehicle("--lockstep")
    ls = Lockstep(client)
    att0, lpn0 = ls.start()
    assert att0.time_boot_ms == 0 and lpn0.time_boot_ms == 0
    assert lpn0.z == 0.0 and att0.roll == 0.0
    # Heartbeats flow on the wall clock, commands and params are served, time stays at 0.
    client.collect(1.2)
    assert sum(m.get_type() == "HEARTBEAT" for m in client.log) >= 2
    assert params(client, "SIM_LOCKSTEP")["SIM_LOCKSTEP"] == 1.0
    assert not any(m.get_type() == "ATTITUDE" and m.time_boot_ms > 0 for m in client.log)
    ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_ATTITUDE)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    att, lpn = ls._group(0)
    assert att.time_boot_ms == lpn.time_boot_ms == 0
    # Each setpoint advances exactly one period (4 ms), state group with equal time_boot_ms.
    for k in range(1, 6):
        att, lpn = ls.actuator(0, 0, 0, 0)
        assert att.time_boot_ms == lpn.time_boot_ms == 4 * k
    # A faster control rate via SET_MESSAGE_INTERVAL(ATTITUDE) changes the period.
    ack = client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 2000)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    assert abs(params(client, "SIM_CTRL_RATE")["SIM_CTRL_RATE"] - 500.0) < 1e-3
    ls.period_ms = 2
    t0 = ls.t_ms
    client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 2000)
    for k in range(1, 5):
        att, lpn = ls.actuator(0, 0, 0, 0)
        assert att.time_boot_ms == lpn.time_boot_ms == t0 + 2 * k
    # SIM_CTRL_RATE is the same knob as a parameter: 125 Hz = 8 ms periods.
    assert client.set_param("SIM_CTRL_RATE", 300.0).param_value == pytest.approx(1e6 / 3333)  # whole us
    assert client.set_param("SIM_CTRL_RATE", 125.0).param_value == 125.0
    client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 8000)
    ls.period_ms = 8
    t1 = ls.t_ms
    att, lpn = ls.actuator(0, 0, 0, 0)
    assert att.time_boot_ms == lpn.time_boot_ms == t1 + 8
    assert proc.stop() == 0


def test_lpn_slower_than_period_is_not_in_every_group(vehicle) -> None:
    _, client = vehicle("--lockstep")
    client.hello()
    client.wait("ATTITUDE", cond=lambda m: m.time_boot_ms == 0)
    seen_att, seen_lpn = 0, 0
    t = 0
    for _ in range(50):
        client.actuator(0, 0, 0, 0)
        t += 4
        client.wait("ATTITUDE", cond=lambda m, t=t: m.time_boot_ms == t)
        seen_att += 1
    client.collect(0.2)
    seen_lpn = sum(1 for m in client.log if m.get_type() == "LOCAL_POSITION_NED" and 0 < m.time_boot_ms <= t)
    # 200 ms of sim time at the default 30 Hz: 6 or 7 messages, not 50.
    assert seen_att == 50 and 5 <= seen_lpn <= 8


def test_hover_equilibrium_then_free_fall(vehicle) -> None:
    _, client = vehicle("--lockstep")
    ls = Lockstep(client)
    ls.start()
    p = params(client, "UCF_THR_MAX", "MPC_THR_HOVER", "UCF_MASS", "UCF_GRAVITY")
    weight = p["UCF_MASS"] * p["UCF_GRAVITY"]
    assert abs(p["MPC_THR_HOVER"] * p["UCF_THR_MAX"] - weight) < 1e-5 * weight
    ls.offboard_and_arm()
    ls.run(100, throttle=0.6)  # climb
    groups = ls.run(250, throttle=p["MPC_THR_HOVER"])  # hover throttle: zero acceleration
    vz = [g[1].vz for g in groups]
    z = [g[1].z for g in groups]
    assert vz[0] < -1.0  # still climbing at the climb's final speed
    assert max(abs(v - vz[0]) for v in vz) < 1e-4
    dz = [(z[k + 1] - z[k]) / 0.004 for k in range(len(z) - 1)]
    assert max(abs(d - vz[0]) for d in dz) < 2e-3
    assert all(g[0].roll == 0.0 and g[0].pitch == 0.0 and g[0].rollspeed == 0.0 for g in groups)
    imu = [
        m
        for m in ls.received
        if m.get_type() == "HIGHRES_IMU" and m.time_usec >= groups[5][0].time_boot_ms * 1000
    ]
    assert imu and all(abs(m.zacc + p["UCF_GRAVITY"]) < 1e-4 for m in imu)
    # Zero throttle in the air: free fall, dv/dt = g exactly, position a parabola.
    ls.received.clear()
    fall = ls.run(150, throttle=0.0)
    airborne = [g for g in fall if g[1].z < -0.05]
    assert len(airborne) > 100
    acc = [(airborne[k + 1][1].vz - airborne[k][1].vz) / 0.004 for k in range(len(airborne) - 1)]
    assert max(abs(a - p["UCF_GRAVITY"]) for a in acc) < 2e-3
    imu = [m for m in ls.received if m.get_type() == "HIGHRES_IMU"]
    assert imu and all(abs(m.zacc) < 1e-4 for m in imu if m.time_usec < airborne[-1][0].time_boot_ms * 1000)
    # It never falls through the floor: on the ground it rests at z = 0.
    rest = ls.run(300, throttle=0.0)
    assert rest[-1][1].z == 0.0 and rest[-1][1].vz == 0.0


def test_torque_free_rotation_conserves_angular_momentum(vehicle) -> None:
    _, client = vehicle("--lockstep")
    ls = Lockstep(client)
    ls.start()
    ack = client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 4000)
    assert ack.result == M.MAV_RESULT_ACCEPTED
    j = params(client, "UCF_IXX", "UCF_IYY", "UCF_IZZ")
    jx, jy, jz = j["UCF_IXX"], j["UCF_IYY"], j["UCF_IZZ"]
    ls.offboard_and_arm()
    ls.run(250, throttle=0.7)  # climb for 1 s
    ls.run(25, roll=0.05, pitch=-0.04, yaw=0.5, throttle=0.7)  # spin up about all three axes
    ls.received.clear()
    ls.run(300, throttle=0.0)  # no thrust, no torque: free flight
    quats = [m for m in ls.received if m.get_type() == "ATTITUDE_QUATERNION"]
    lpn = {m.time_boot_ms: m for m in ls.received if m.get_type() == "LOCAL_POSITION_NED"}
    quats = [m for m in quats if m.time_boot_ms in lpn and lpn[m.time_boot_ms].z < -0.05]
    assert len(quats) > 200
    hs, es, ws = [], [], []
    for m in quats:
        w = (m.rollspeed, m.pitchspeed, m.yawspeed)
        hs.append(quat_rotate((m.q1, m.q2, m.q3, m.q4), (jx * w[0], jy * w[1], jz * w[2])))
        es.append(0.5 * (jx * w[0] ** 2 + jy * w[1] ** 2 + jz * w[2] ** 2))
        ws.append(w)
    h0 = hs[0]
    n0 = math.sqrt(sum(v * v for v in h0))
    assert n0 > 1e-3
    assert max(math.dist(h, h0) for h in hs) < 2e-5 * n0
    assert max(abs(e - es[0]) for e in es) < 2e-5 * es[0]
    # The body rates themselves change (an asymmetric body tumbles): the check is not trivial.
    assert max(math.dist(w, ws[0]) for w in ws) > 1e-2


def test_ideal_rate_loop_reaches_its_rates_in_one_period(vehicle) -> None:
    _, client = vehicle("--lockstep", "--rate-loop", "ideal")
    ls = Lockstep(client)
    ls.start()
    p = params(client, "MPC_THR_HOVER", "UCF_IXX", "UCF_IYY", "UCF_IZZ")
    ls.offboard_and_arm()
    ls.run(150, throttle=0.6)
    hover = p["MPC_THR_HOVER"]
    targets = [(0.3, -0.2, 0.1), (0.5, 0.1, -0.2), (0.0, 0.0, 0.0)]
    for w_sp in targets:
        for _ in range(3):
            att, _lpn = ls.step(lambda w_sp=w_sp: client.rates(*w_sp, hover))
        got = (att.rollspeed, att.pitchspeed, att.yawspeed)
        assert math.dist(got, w_sp) < 1e-3, (got, w_sp)
    tgt = [m for m in ls.received if m.get_type() == "ATTITUDE_TARGET"]
    assert tgt and tgt[-1].type_mask & 128


def _trace(vehicle, *args: str, n: int = 150) -> list[tuple[int, bytes]]:
    proc, client = vehicle("--lockstep", *args)
    ls = Lockstep(client)
    ls.start()
    ls.offboard_and_arm()
    for k in range(n):
        ls.actuator(
            0.02 * math.sin(0.05 * k), 0.01 * math.cos(0.03 * k), 0.1, 0.55 + 0.1 * math.sin(0.02 * k)
        )
    client.collect(0.1)
    proc.stop()
    return [(m.get_msgId(), bytes(m.get_payload())) for m in client.log if m.get_type() != "HEARTBEAT"]


def test_lockstep_is_deterministic(vehicle) -> None:
    a = _trace(vehicle, "--profile", "realistic", "--seed", "7")
    b = _trace(vehicle, "--profile", "realistic", "--seed", "7")
    c = _trace(vehicle, "--profile", "realistic", "--seed", "8")
    assert len(a) > 500
    assert a == b
    assert a != c  # noise and gusts depend on the seed: the comparison can fail


def test_free_run_after_lockstep_timeout_then_resume(vehicle) -> None:
    _, client = vehicle("--lockstep", "--lockstep-timeout", "0.3")
    ls = Lockstep(client)
    ls.start()
    ls.run(10)
    t_stop = ls.t_ms
    client.collect(1.0)
    late = [m.time_boot_ms for m in client.log if m.get_type() == "ATTITUDE"]
    # About 0.7 s of free run at 250 Hz (ATTITUDE keeps its lockstep interval).
    assert max(late) - t_stop > 400
    texts = [m.text for m in client.log if m.get_type() == "STATUSTEXT"]
    assert any("free-running" in t for t in texts)
    ls.t_ms = max(late)
    client.actuator(0, 0, 0, 0)
    t0 = time.monotonic()
    # Back in lockstep: the next groups advance exactly one period per setpoint.
    att = client.wait("ATTITUDE", 3.0)
    while time.monotonic() - t0 < 0.2:
        m = client.recv(0.05)
        if m is not None and m.get_type() == "ATTITUDE":
            att = m
    t_resume = att.time_boot_ms
    ls.t_ms = t_resume
    for k in range(1, 4):
        a, _ = ls.actuator(0, 0, 0, 0)
        assert a.time_boot_ms == t_resume + 4 * k


def test_attitude_quaternion_setpoint_is_tracked(vehicle) -> None:
    from ucfas_mav.core.frames import euler_zyx_to_quat

    _, client = vehicle("--lockstep", "--autopilot", "ardupilot", "--param", "GUID_OPTIONS=8")
    ls = Lockstep(client)
    ls.start()
    assert client.command(M.MAV_CMD_DO_SET_MODE, 1, 20).result == M.MAV_RESULT_ACCEPTED  # GUIDED_NOGPS
    assert client.arm() == M.MAV_RESULT_ACCEPTED
    hover = client.param("MOT_THST_HOVER").param_value
    # Yaw kept at its current 0 (PX4-style yaw weighting turns yaw slowly, ~1 s time constant).
    q = list(euler_zyx_to_quat(math.radians(10.0), math.radians(-5.0), 0.0))
    for _ in range(100):  # lift off the ground first (level, GUID_OPTIONS bit 3: thrust is thrust)
        ls.step(lambda: client.mav.set_attitude_target_send(0, 1, 1, 7, [1, 0, 0, 0], 0, 0, 0, 0.6))
    for _ in range(400):  # rates ignored (type_mask 7): attitude + thrust
        att, _ = ls.step(lambda: client.mav.set_attitude_target_send(0, 1, 1, 7, q, 0, 0, 0, hover))
    assert math.degrees(att.roll) == pytest.approx(10.0, abs=0.05)
    assert math.degrees(att.pitch) == pytest.approx(-5.0, abs=0.05)
    assert math.degrees(att.yaw) == pytest.approx(0.0, abs=0.2)  # yaw settles last
    tgt = [m for m in ls.received if m.get_type() == "ATTITUDE_TARGET"][-1]
    assert tgt.type_mask == 0 and tgt.q == pytest.approx(q, abs=1e-6) and tgt.thrust == pytest.approx(hover)
