"""One hostile packet must never end the vehicle: out-of-range command parameters over real
UDP are refused (or answered) like PX4 does, nothing fails to encode, the statistics are
written on every exit, event memory is bounded, PARAM_REQUEST_LIST is paced."""

from __future__ import annotations

import signal
import time

import pytest
from support.vehicle_process import M

from sim_vehicle.mavlink_io import LinkCounters, MavEndpoint
from sim_vehicle.modes import EVENTS_KEPT, ModeMachine, Profile, Timeouts

DENIED = M.MAV_RESULT_DENIED
ACCEPTED = M.MAV_RESULT_ACCEPTED


def test_message_interval_commands_with_values_their_answer_cannot_carry_are_denied(vehicle) -> None:
    """GET/SET_MESSAGE_INTERVAL and REQUEST_MESSAGE(MESSAGE_INTERVAL) with ids or intervals
    outside MESSAGE_INTERVAL's uint16 / int32 fields: DENIED, and the vehicle answers on."""
    proc, client = vehicle()
    client.hello()
    for mid in (70000.0, -5.0, 1e38, 65536.0):
        assert client.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, mid).result == DENIED, mid
    for p2 in (70000.0, -1.0, 1e38):
        ack = client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_MESSAGE_INTERVAL, p2)
        assert ack.result == DENIED, p2
    assert client.command(M.MAV_CMD_REQUEST_MESSAGE, 1e38).result == DENIED
    assert client.command_int(M.MAV_CMD_REQUEST_MESSAGE, -3.0).result == DENIED
    for mid, interval in ((M.MAVLINK_MSG_ID_HEARTBEAT, 3e9), (M.MAVLINK_MSG_ID_ATTITUDE, 1e38),
                          (M.MAVLINK_MSG_ID_ATTITUDE, -2.0), (1e38, 10000.0), (-7.0, 10000.0)):
        assert client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, interval).result == DENIED, (mid, interval)
    for mid in (M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_ATTITUDE):
        assert client.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, mid).result == ACCEPTED
        mi = client.wait("MESSAGE_INTERVAL", cond=lambda m, mid=mid: m.message_id == mid)
        assert 0 < mi.interval_us < 2**31
    assert proc.stop() == 0
    c = proc.stats()["counters"]
    assert c["pack_errors"] == 0 and c["handler_errors"] == 0


def test_ardupilot_set_mode_with_a_custom_mode_out_of_uint32_is_denied(vehicle) -> None:
    proc, client = vehicle("--autopilot", "ardupilot")
    client.hello()
    ack = client.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 1e38)
    assert ack.result == DENIED
    assert client.heartbeat_now().custom_mode < 2**32  # the heartbeat still encodes
    assert proc.stop() == 0 and proc.stats()["counters"]["pack_errors"] == 0


def test_every_command_with_extreme_parameters_leaves_the_vehicle_answering(vehicle) -> None:
    proc, client = vehicle("--lockstep")
    client.hello()
    extremes = (1e38, -1e38, 3e9, -5.0, 70000.0, 0.5, float("nan"), float("inf"))
    commands = (
        M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND,
        M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE,
        M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    )
    for cmd in commands:
        for v in extremes:
            for k in range(7):
                p = [0.0] * 7
                p[k] = v
                client.mav.command_long_send(1, 1, cmd, 0, *p)
            p = [v] * 7
            client.mav.command_long_send(1, 1, cmd, 0, *p)
            client.collect(0.002)
    client.collect(0.3)
    assert proc.alive()
    assert client.command(M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE).result == ACCEPTED
    hb = client.heartbeat_now()
    assert hb.type == M.MAV_TYPE_QUADROTOR
    assert proc.stop() == 0
    c = proc.stats()["counters"]
    assert c["pack_errors"] == 0 and c["handler_errors"] == 0


def test_a_message_that_cannot_be_encoded_is_dropped_and_counted_not_raised() -> None:
    class _Sink:
        datagram = True

        def __init__(self) -> None:
            self.sent: list[bytes] = []

        def send(self, data: bytes) -> None:
            self.sent.append(data)

    errors: list[str] = []
    counters = LinkCounters()
    ep = MavEndpoint(_Sink(), counters)  # type: ignore[arg-type]
    ep.log_error = errors.append
    ep.send(M.MAVLink_message_interval_message(70000, 5))  # uint16 field
    ep.send(M.MAVLink_message_interval_message(5, 3_000_000_000))  # int32 field
    ep.send(M.MAVLink_message_interval_message(5, 1000))
    assert counters.pack_errors == 2 and counters.tx_messages == 1 and len(errors) == 1


def test_stats_json_is_written_even_when_the_loop_dies(tmp_path, monkeypatch) -> None:
    """An internal error in the loop: exit 1, one error line, and --stats-json still written."""
    from sim_vehicle import cli, server

    def boom(self, should_stop=None) -> None:
        raise RuntimeError("simulated fault")

    monkeypatch.setattr(server.VehicleServer, "run", boom)
    stats = tmp_path / "s.json"
    code = cli.main(["--bind-host", "127.0.0.1", "--bind-port", "0", "--quiet", "--stats-json", str(stats)])
    assert code == 1
    import json

    st = json.loads(stats.read_text())
    assert st["exit_reason"].startswith("internal error: RuntimeError: simulated fault")


def test_mode_machine_events_are_a_bounded_ring_with_a_total() -> None:
    mm = ModeMachine(Profile.PX4, Timeouts())
    for k in range(3 * EVENTS_KEPT):
        mm.request_arm(1.0, True, True, k * 0.01)
        mm.request_arm(0.0, True, True, k * 0.01)
    assert len(mm.events) == EVENTS_KEPT and mm.events_total >= 6 * EVENTS_KEPT - 2
    assert mm.events[-1].startswith("disarmed")


@pytest.mark.slow
def test_a_forced_arm_disarm_flood_keeps_vehicle_memory_flat(vehicle) -> None:
    """100,000 forced ARM/DISARM over UDP: the vehicle's RSS grows by less than 10 MB."""
    proc, client = vehicle()
    client.hello()

    def rss_kb() -> int:
        with open(f"/proc/{proc.proc.pid}/status") as f:
            return next(int(line.split()[1]) for line in f if line.startswith("VmRSS"))

    arm = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 21196, 0, 0, 0, 0, 0)
    disarm = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
    frames = [arm.pack(client.mav), disarm.pack(client.mav)]

    def flood(n: int) -> None:
        for k in range(n):
            client.raw(frames[k & 1])
            if k % 200 == 0:
                client.conn.recv(65535)  # keep our socket drained
                time.sleep(0.002)

    flood(20_000)
    time.sleep(0.5)
    base = rss_kb()
    flood(100_000)
    time.sleep(0.5)
    grown_mb = (rss_kb() - base) / 1024
    assert proc.alive()
    proc.stop(sig=signal.SIGTERM)
    st = proc.stats()
    assert st["events_total"] > len(st["events"]) and len(st["events"]) <= EVENTS_KEPT
    assert grown_mb < 10, grown_mb


def test_param_request_list_is_paced_and_restarts_instead_of_multiplying(vehicle) -> None:
    """One request: one list. A flood of requests restarts the list (PX4's cursor) and the
    vehicle sends at most PARAM_LIST_BURST values per 1 ms pass, however fast they come."""
    from sim_vehicle.server import PARAM_LIST_BURST, PARAM_LIST_PASS_S

    proc, client = vehicle()
    client.hello()
    client.collect(0.2)
    client.mav.param_request_list_send(1, 1)
    values = [m for m in client.collect(0.5) if m.get_type() == "PARAM_VALUE"]
    count = values[0].param_count
    assert sorted(m.param_index for m in values) == list(range(count))  # exactly one list
    req = M.MAVLink_param_request_list_message(1, 1).pack(client.mav)
    n = 5000
    t0 = time.monotonic()
    got = 0
    for k in range(n):
        client.raw(req)
        if k % 50 == 0:
            got += sum(m.get_type() == "PARAM_VALUE" for m in client.collect(0.0005))
    got += sum(m.get_type() == "PARAM_VALUE" for m in client.collect(0.5))
    elapsed_s = time.monotonic() - t0
    bound = PARAM_LIST_BURST * (elapsed_s / PARAM_LIST_PASS_S + 1)
    assert got <= bound, (got, bound)
    assert got < 0.5 * n * count  # unpaced it would be n * count
    assert proc.stop() == 0
    assert proc.stats()["param_list_requests"] == n + 1
