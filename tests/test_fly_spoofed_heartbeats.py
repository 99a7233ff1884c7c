"""Spoofed HEARTBEATs on udpout and tcp, and genuine mode changes and disarms, over real
sockets: the bundled vehicle in real time, ``ucfas-mav fly --connect`` as a subprocess, and
between them a MAVLink router (UDP to the vehicle; UDP or a TCP server to the bridge) that
also forwards a third party's frames, as mavlink-router or MAVProxy do.

The spoofer sends HEARTBEATs with the vehicle's ids showing it disarmed or in another mode,
at 20 Hz, both through the router (the same stream or source address as the vehicle's) and,
on UDP, from a socket of its own. Once they aborted the flight; now the flight completes.
A real mode change or disarm commanded at the vehicle by a ground station (the pilot, a
failsafe) still ends the flight within one telemetry period of the vehicle's own heartbeat
showing it, while the spoofer shows the vehicle armed in OFFBOARD all along."""

from __future__ import annotations

import json
import os
import select
import socket
import subprocess
import threading
import time
from pathlib import Path

import pytest
from support.ports import PYTHON, REPO, free_tcp_port
from support.vehicle_process import PX4_LAND, PX4_OFFBOARD, M, VehicleProcess

from ucfas_mav.analysis.run import analyze
from ucfas_mav.core.types import Direction
from ucfas_mav.log.reader import open_log

pytestmark = pytest.mark.slow

ENV = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}
_ARMED = M.MAV_MODE_FLAG_SAFETY_ARMED
#: the spoofer's heartbeats show system_status EMERGENCY (the vehicle never does): counted in the log
_SPOOF_STATUS = M.MAV_STATE_EMERGENCY
_BASE = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def _frames(buf: bytearray) -> list[bytes]:
    """Whole MAVLink 2 frames cut off the front of ``buf`` (a TCP byte stream)."""
    out = []
    while True:
        while buf and buf[0] != 0xFD:
            del buf[0]
        if len(buf) < 10:
            return out
        n = 12 + buf[1] + (13 if buf[2] & 1 else 0)
        if len(buf) < n:
            return out
        out.append(bytes(buf[:n]))
        del buf[:n]


class Router:
    """Vehicle <-> bridge relay: UDP to the vehicle, UDP or a TCP server to the bridge; it
    also forwards ``inject()``ed frames of a third party to the bridge."""

    def __init__(self, downstream: str) -> None:
        self.up = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.up.bind(("127.0.0.1", 0))
        self.up_port = self.up.getsockname()[1]
        self.vehicle: tuple[str, int] | None = None
        self.tcp = downstream == "tcp"
        if self.tcp:
            self.listen = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.listen.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.port = free_tcp_port()
            self.listen.bind(("127.0.0.1", self.port))
            self.listen.listen(1)
            self.conn: socket.socket | None = None
        else:
            self.down = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.down.bind(("127.0.0.1", 0))
            self.port = self.down.getsockname()[1]
        self.bridge: tuple[str, int] | None = None
        self.vehicle_armed = threading.Event()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _to_bridge(self, data: bytes) -> None:
        with self._lock:
            try:
                if self.tcp:
                    if self.conn is not None:
                        self.conn.sendall(data)
                elif self.bridge is not None:
                    self.down.sendto(data, self.bridge)
            except OSError:
                pass

    def inject(self, frame: bytes) -> None:
        """A third party's frame, forwarded to the bridge between the vehicle's datagrams."""
        self._to_bridge(frame)

    def _run(self) -> None:
        stream = bytearray()
        while not self._stop.is_set():
            socks = [self.up]
            if self.tcp:
                socks.append(self.conn if self.conn is not None else self.listen)
            else:
                socks.append(self.down)
            ready, _, _ = select.select(socks, [], [], 0.05)
            for s in ready:
                if s is self.up:
                    data, self.vehicle = self.up.recvfrom(65535)
                    if b"\xfd" in data and self._armed_heartbeat(data):
                        self.vehicle_armed.set()
                    self._to_bridge(data)
                elif self.tcp and s is self.listen:
                    self.conn, _ = self.listen.accept()
                    self.conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                elif self.tcp:
                    try:
                        chunk = s.recv(65535)
                    except OSError:
                        chunk = b""
                    if not chunk:
                        return
                    stream += chunk
                    for f in _frames(stream):
                        if self.vehicle is not None:
                            self.up.sendto(f, self.vehicle)
                else:
                    data, self.bridge = self.down.recvfrom(65535)
                    if self.vehicle is not None:
                        self.up.sendto(data, self.vehicle)

    @staticmethod
    def _armed_heartbeat(data: bytes) -> bool:
        mav = M.MAVLink(None, 255, 0)
        mav.robust_parsing = True
        for m in mav.parse_buffer(data) or ():
            if m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and m.base_mode & _ARMED:
                return True
        return False

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        for name in ("up", "down", "listen", "conn"):
            s = getattr(self, name, None)
            if s is not None:
                s.close()


def _spoof(router: Router, stop: threading.Event, contents: list[tuple[int, int]], sent: list[int]) -> None:
    """HEARTBEATs with the vehicle's ids (1, 1) at 20 Hz once it is armed: through the router
    and, on UDP, from the spoofer's own socket to the bridge's address."""
    mav = M.MAVLink(None, 1, 1)
    own = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    router.vehicle_armed.wait(120)
    k = 0
    while not stop.wait(0.05):
        base, custom = contents[k % len(contents)]
        hb = M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, 12, base, custom, _SPOOF_STATUS, 3)
        hb = bytes(hb.pack(mav))
        router.inject(hb)
        if not router.tcp and router.bridge is not None:
            own.sendto(hb, router.bridge)
        k += 1
        sent[0] = k
    own.close()


def _fly(
    tmp_path: Path, transport: str, contents: list[tuple[int, int]], gcs_command=None, *vehicle_args: str
):
    router = Router(transport)
    vehicle = VehicleProcess(*vehicle_args, remote_port=router.up_port)
    stop = threading.Event()
    sent = [0]
    spoofer = threading.Thread(target=_spoof, args=(router, stop, contents, sent), daemon=True)
    spoofer.start()
    commanded: list[float] = []

    def gcs() -> None:  # a ground station on its own port, talking to the vehicle directly
        if not router.vehicle_armed.wait(120) or stop.wait(1.0):
            return
        mav = M.MAVLink(None, 255, 190)
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        commanded.append(time.time())
        s.sendto(bytes(gcs_command.pack(mav)), ("127.0.0.1", vehicle.bind_port))
        s.close()

    if gcs_command is not None:
        threading.Thread(target=gcs, daemon=True).start()
    url = f"tcp:127.0.0.1:{router.port}" if transport == "tcp" else f"udpout:127.0.0.1:{router.port}"
    try:
        proc = subprocess.run(
            [PYTHON, "-m", "ucfas_mav", "fly", "--connect", url, "--trajectory", "hover",
             "--duration", "20" if gcs_command is None else "8", "--settle", "0.5",
             "--json", "--logs", str(tmp_path)],
            capture_output=True, text=True, timeout=240, cwd=tmp_path, env=ENV,
        )
    finally:
        stop.set()
        spoofer.join(5)
        vehicle.stop()
        router.close()
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc, json.loads(proc.stdout.strip().splitlines()[-1]), sent[0], commanded


_SPOOFED = [(_BASE, PX4_OFFBOARD), (_BASE | _ARMED, PX4_LAND)]  # disarmed; armed in AUTO.LAND


@pytest.mark.parametrize("transport", ["udpout", "tcp"])
def test_spoofed_heartbeats_do_not_end_the_flight(tmp_path: Path, transport: str) -> None:
    proc, out, sent, _ = _fly(tmp_path, transport, _SPOOFED, None, "--lockstep")
    assert proc.returncode == 0 and out["ok"] is True, (out["message"], proc.stderr[-2000:])
    assert sent > 40  # over 2 s of spoofing, beyond the 2.5 s hold with the flight around it (20 s of plan)
    c = out["counters"]
    if transport == "udpout":
        assert c["rx_foreign"] >= sent // 2  # the spoofer's own socket: never heard
    # The forwarded ones: heard (in the log), not believed. The log also holds those the link
    # read after the flight's counters were taken (up to ~0.5 s of them); how many arrive at
    # all depends on how long the bridge takes to exit, not on the gate.
    with open_log(out["log"]) as lg:
        heard = sum(
            d.fields["_compid"] == 1 and d.fields["system_status"] == _SPOOF_STATUS
            for d in lg.iter_decoded(Direction.RX, ["HEARTBEAT"])
        )
    assert heard > 20 and c["heartbeats_out_of_sequence"] >= heard - 10, (heard, c)
    assert out["position_rms_m"] < 0.01
    # The analysis shows what the bridge believed: armed in OFFBOARD from arming to landing,
    # the spoofer's claims apart, every heard one of them refused.
    a = analyze(out["log"])
    assert a.heartbeat_verdicts and all(m.system_status != _SPOOF_STATUS for m in a.modes), a.modes
    spoofed = [m for m in a.refused_modes if m.system_status == _SPOOF_STATUS]
    assert sum(m.heartbeats for m in spoofed) == heard
    armed = [m for m in a.modes if m.armed]
    assert armed and all(m.custom_mode == PX4_OFFBOARD for m in armed), a.modes



def _abort_delay_s(log: str, needle: str, shown, after_s: float) -> float:
    """Host time from the vehicle's first HEARTBEAT after ``after_s`` [s since epoch] showing
    the change (``shown``) to the bridge's log line saying the flight ended (``needle``) [s]."""
    with open_log(log) as lg:
        first = min(
            d.host_time_ns
            for d in lg.iter_decoded(Direction.RX, ["HEARTBEAT"])
            if d.fields["_compid"] == 1 and d.host_time_ns >= after_s * 1e9 and shown(d.fields)
        )
        said = min(
            m.publish_time_ns for m in lg.iter_messages("/foxglove/log") if needle in m.json()["message"]
        )
    return (said - first) * 1e-9


_DISARM = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 21196, 0, 0, 0, 0, 0)
_LAND = M.MAVLink_command_long_message(1, 1, M.MAV_CMD_DO_SET_MODE, 0, _BASE, 4, 6, 0, 0, 0, 0)


@pytest.mark.parametrize(
    ("transport", "command", "said", "shown"),
    [
        ("udpout", _DISARM, "disarmed in flight", lambda f: not f["base_mode"] & _ARMED),
        ("tcp", _LAND, "left OFFBOARD", lambda f: f["custom_mode"] == PX4_LAND),
    ],
    ids=["udpout-disarm", "tcp-mode-change"],
)
def test_a_real_disarm_or_mode_change_ends_the_flight_at_the_vehicles_heartbeat(
    tmp_path: Path, transport: str, command, said: str, shown
) -> None:
    masking = [(_BASE | _ARMED, PX4_OFFBOARD)]  # the spoofer insists it is still armed in OFFBOARD
    proc, out, sent, commanded = _fly(tmp_path, transport, masking, command)
    assert commanded, ("the flight ended before the command was sent", out["message"], proc.stderr[-1500:])
    assert proc.returncode == 3 and out["ok"] is False, (out["message"], proc.stderr[-2000:])
    assert said in out["message"] and sent > 10
    # Within one telemetry period of the vehicle's own heartbeat (believed in sequence), not
    # after the hold (2.5 s), whatever the spoofer's heartbeats said in between.
    delay = _abort_delay_s(out["log"], said, shown, commanded[0])
    assert 0.0 <= delay < 0.5, delay
    # The analysis shows the real change, not the spoofer's "still armed in OFFBOARD".
    a = analyze(out["log"])
    assert all(m.system_status != _SPOOF_STATUS for m in a.modes), a.modes
    last_armed = max(i for i, m in enumerate(a.modes) if m.armed and m.custom_mode == PX4_OFFBOARD)
    after = a.modes[last_armed + 1:]
    assert after and any(shown({"base_mode": m.base_mode, "custom_mode": m.custom_mode}) for m in after)
    spoofed = [m for m in a.refused_modes if m.system_status == _SPOOF_STATUS]
    assert spoofed and all(m.armed and m.custom_mode == PX4_OFFBOARD for m in spoofed)
