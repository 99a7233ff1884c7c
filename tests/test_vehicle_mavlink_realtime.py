"""Real-time schedule of the bundled vehicle: one state group per datagram, on a drift-free
deadline grid, skip-ahead (never a burst) when behind, stall re-anchoring.

In-process tests drive :meth:`VehicleServer.advance_realtime` with chosen monotonic times
over a real UDP socket (exact, machine-load independent); the subprocess test runs the real
``python -m sim_vehicle`` in real time at 1 kHz with a client answering every state.
"""

from __future__ import annotations

import itertools
import json
import os
import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from conftest import REPO
from pymavlink.dialects.v20 import ardupilotmega as M  # noqa: N812

from sim_vehicle import server as server_mod
from sim_vehicle.config import VehicleConfig
from sim_vehicle.mavlink_io import LinkCounters, MavEndpoint, UdpTransport
from sim_vehicle.server import (
    _MAX_CATCHUP_STEPS,
    ServerOptions,
    VehicleServer,
    set_fifo_priority,
    set_timer_slack_ns,
)
from sim_vehicle.services import CommandArgs
from sim_vehicle.telemetry import MSG_ATTITUDE, MSG_LOCAL_POSITION_NED

MS = 1_000_000  # [ns]


class Rig:
    """A real-time VehicleServer on 127.0.0.1 sending to ``self.rx`` (no run loop)."""

    def __init__(self, options: ServerOptions | None = None) -> None:
        self.rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.rx.bind(("127.0.0.1", 0))
        self.rx.settimeout(0.2)
        self.tr = UdpTransport("127.0.0.1", 0, "127.0.0.1", self.rx.getsockname()[1])
        self.ep = MavEndpoint(self.tr, LinkCounters())
        self.srv = VehicleServer(VehicleConfig(), self.ep, options or ServerOptions())
        self.base_ns = 10_000 * MS
        self.srv._anchor_ns = self.base_ns
        self.srv._anchor_us = 0
        self.parser = M.MAVLink(None)
        self.parser.robust_parsing = True

    def interval(self, msg_id: int, interval_us: int) -> None:
        ack = self.srv._cmd_set_interval(
            CommandArgs(M.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, interval_us, 0, 0, 0, 0, 0), 255, 190)
        )
        assert ack.result == M.MAV_RESULT_ACCEPTED

    def advance_to_ms(self, wall_ms: float) -> None:
        """Run the loop's physics + send step as if woken at base + ``wall_ms``."""
        self.ep.begin_batch()
        self.srv.advance_realtime(self.base_ns + int(wall_ms * MS))
        self.ep.flush()

    def datagrams(self) -> list[list[object]]:
        """Every datagram waiting, each parsed on its own."""
        out = []
        self.rx.settimeout(0.05)
        while True:
            try:
                data = self.rx.recv(65535)
            except TimeoutError:
                return out
            out.append(self.parser.parse_buffer(data) or [])

    def close(self) -> None:
        self.ep.close()
        self.rx.close()


@pytest.fixture
def rig() -> Iterator[Rig]:
    r = Rig()
    try:
        yield r
    finally:
        r.close()


def _groups(datagrams: list[list[object]]) -> list[tuple[list[int], list[int]]]:
    """Per datagram holding state: (ATTITUDE time_boot_ms list, LOCAL_POSITION_NED list)."""
    out = []
    for msgs in datagrams:
        att = [m.time_boot_ms for m in msgs if m.get_type() == "ATTITUDE"]
        lpn = [m.time_boot_ms for m in msgs if m.get_type() == "LOCAL_POSITION_NED"]
        if att or lpn:
            out.append((att, lpn))
    return out


def test_on_time_each_period_is_one_datagram_with_one_paired_group(rig: Rig) -> None:
    rig.interval(MSG_ATTITUDE, 1000)
    rig.interval(MSG_LOCAL_POSITION_NED, 1000)
    rig.datagrams()
    for k in range(1, 41):
        rig.advance_to_ms(k + 0.02)  # woken 20 us after each 1 ms deadline
    groups = _groups(rig.datagrams())
    assert [g for g in groups] == [([k], [k]) for k in range(1, 41)]
    st = rig.srv.stats
    assert (st.realtime_overruns, st.realtime_skipped_groups, st.realtime_stalls) == (0, 0, 0)
    assert st.realtime_late_max_us == 20


def test_late_by_periods_skips_ahead_and_counts_never_bursts(rig: Rig) -> None:
    rig.interval(MSG_ATTITUDE, 1000)
    rig.interval(MSG_LOCAL_POSITION_NED, 1000)
    for k in range(1, 6):
        rig.advance_to_ms(k)
    rig.datagrams()
    rig.advance_to_ms(5.9)  # late, but less than a period: nothing due yet at 5 ms steps
    rig.advance_to_ms(6.7)  # group 6, 0.7 ms late: sent (its successor is not due)
    rig.advance_to_ms(11.3)  # groups 7..11 due: 7..10 skipped, only 11 goes out
    rig.advance_to_ms(12.01)
    groups = _groups(rig.datagrams())
    assert groups == [([6], [6]), ([11], [11]), ([12], [12])]
    st = rig.srv.stats
    assert st.realtime_overruns == 1 and st.realtime_skipped_groups == 4
    assert st.realtime_late_max_us == 4300  # group 7 was due at 7 ms
    assert rig.srv.t_us == 12_000 and st.physics_steps == 12  # physics never skipped


def test_stall_reanchors_sim_time_instead_of_catching_up(rig: Rig) -> None:
    rig.interval(MSG_ATTITUDE, 1000)
    rig.interval(MSG_LOCAL_POSITION_NED, 1000)
    rig.advance_to_ms(1)
    rig.datagrams()
    rig.advance_to_ms(2001)  # 2 s stall (a debugger)
    assert rig.srv.stats.realtime_stalls == 1
    assert rig.srv.t_us == 1000 + _MAX_CATCHUP_STEPS * 1000  # sim time slowed down, no burst
    rig.advance_to_ms(2002)
    t = rig.srv.t_us * 1e-3
    assert _groups(rig.datagrams()) == [([t - 1], [t - 1]), ([t], [t])]


def test_same_interval_streams_share_the_grid_even_when_set_apart(rig: Rig) -> None:
    """250 Hz: ATTITUDE and LOCAL_POSITION_NED set 3 ms apart still go out together."""
    rig.interval(MSG_ATTITUDE, 4000)
    for k in range(1, 4):
        rig.advance_to_ms(k)
    rig.datagrams()
    rig.interval(MSG_LOCAL_POSITION_NED, 4000)
    for k in range(4, 30):
        rig.advance_to_ms(k)
    groups = _groups(rig.datagrams())
    assert groups == [([k], [k]) for k in range(4, 30, 4)]


def test_deadlines_are_whole_steps_from_the_anchor_no_drift(rig: Rig) -> None:
    rig.interval(MSG_ATTITUDE, 1000)
    for k in range(1, 5001):
        # woken at irregular lateness; the next deadline stays on the 1 ms grid exactly
        rig.srv.advance_realtime(rig.base_ns + k * MS + (k * 7919) % 300_000)
        assert rig.srv.realtime_deadline_ns() == rig.base_ns + (k + 1) * MS
    rig.datagrams()


def test_timer_slack_is_set_for_the_calling_thread() -> None:
    if not sys.platform.startswith("linux"):
        pytest.skip("Linux only")
    path = Path(f"/proc/self/task/{threading.get_native_id()}/timerslack_ns")
    before = path.read_text().strip() if path.exists() else None
    try:
        assert set_timer_slack_ns(1000)
        if before is not None:
            assert path.read_text().strip() == "1000"
    finally:
        set_timer_slack_ns(int(before) if before else 50_000)


def test_options_refuse_a_bad_priority() -> None:
    with pytest.raises(ValueError, match="priority"):
        ServerOptions(realtime_priority=100)


LISTEN_RE = re.compile(r"listening on udp [\d.]+:(\d+)")


def test_subprocess_1khz_one_group_per_datagram_each_answered(tmp_path: Path) -> None:
    """The real vehicle in real time at 1 kHz, a client answering every state for 2 s."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    stats = tmp_path / "stats.json"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_vehicle", "--bind-host", "127.0.0.1", "--bind-port", "0",
         "--remote-port", str(sock.getsockname()[1]), "--quiet", "--stats-json", str(stats)],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env=dict(os.environ, MAVLINK20="1", PYTHONPATH=str(REPO)),
    )  # fmt: skip
    try:
        assert proc.stdout is not None
        m = LISTEN_RE.search(proc.stdout.readline())
        assert m, "vehicle did not start"
        addr = ("127.0.0.1", int(m.group(1)))
        mav = M.MAVLink(None, 255, 190)
        sock.sendto(M.MAVLink_heartbeat_message(18, 8, 0, 0, 0, 3).pack(mav), addr)
        for mid in (MSG_ATTITUDE, MSG_LOCAL_POSITION_NED):
            cmd = M.MAVLink_command_long_message(
                1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, mid, 1000, 0, 0, 0, 0, 0
            )
            sock.sendto(cmd.pack(mav), addr)
        parser = M.MAVLink(None)
        parser.robust_parsing = True
        sock.settimeout(1.0)
        rows: list[tuple[list[int], list[int]]] = []
        t_end = time.monotonic() + 2.5
        while time.monotonic() < t_end:
            msgs = parser.parse_buffer(sock.recv(65535)) or []
            att = [x.time_boot_ms for x in msgs if x.get_type() == "ATTITUDE"]
            lpn = [x.time_boot_ms for x in msgs if x.get_type() == "LOCAL_POSITION_NED"]
            if att:
                rows.append((att, lpn))
                sp = M.MAVLink_set_actuator_control_target_message(0, 0, 1, 1, [0.0] * 8)
                sock.sendto(sp.pack(mav), addr)
        proc.terminate()
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)
        sock.close()
    rows = rows[len(rows) // 5 :]  # from when both intervals are in effect
    assert len(rows) > 500
    assert all(len(att) == 1 and lpn == att for att, lpn in rows), "one paired group per datagram"
    t = [att[0] for att, _ in rows]
    assert all(b > a for a, b in itertools.pairwise(t))
    st = json.loads(stats.read_text())
    skipped = sum(b - a - 1 for a, b in itertools.pairwise(t))
    # Groups missing from the stream are exactly the ones the vehicle reports skipped (or
    # lost to a stall), never bunched; the wall clock keeps sim time.
    assert skipped <= st["realtime_skipped_groups"] + 250 * st["realtime_stalls"]
    assert st["setpoints_applied"] >= len(rows) - 5
    assert 0.9 < st["sim_time_s"] / st["wall_time_s"] < 1.01
    assert st["realtime_priority"] == (10 if _fifo_allowed() else 0)


def _fifo_allowed() -> bool:
    ok = set_fifo_priority(1)
    set_fifo_priority(0)
    return ok


def test_fifo_priority_is_taken_then_dropped_by_the_load_valve(rig: Rig, monkeypatch) -> None:
    """Real time asks for SCHED_FIFO; a loop busier than the valve's share drops back to normal."""
    if not _fifo_allowed():
        pytest.skip("SCHED_FIFO not permitted here")
    seen: list[int] = []

    def should_stop() -> bool:
        seen.append(os.sched_getscheduler(0) & ~os.SCHED_RESET_ON_FORK)
        return time.monotonic() > t_stop

    monkeypatch.setattr(server_mod, "RT_PRIORITY_MAX_LOAD_PERMILLE", -1)  # any load trips it
    t_stop = time.monotonic() + 1.4
    rig.srv.run(should_stop)
    assert seen[0] == os.SCHED_FIFO and seen[-1] == os.SCHED_OTHER
    assert rig.srv.stats.realtime_priority == 0
    assert any("back to normal scheduling" in e for e in rig.srv.stats.events)
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_lockstep_and_priority_zero_never_change_the_scheduling(monkeypatch) -> None:
    calls: list[int] = []
    monkeypatch.setattr(server_mod, "set_fifo_priority", lambda p: calls.append(p) or True)
    for opts in (ServerOptions(lockstep=True), ServerOptions(realtime_priority=0)):
        r = Rig(opts)
        try:
            t_stop = time.monotonic() + 0.2
            r.srv.run(lambda t=t_stop: time.monotonic() > t)
        finally:
            r.close()
    assert calls == []
