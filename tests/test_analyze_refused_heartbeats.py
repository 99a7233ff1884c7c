"""``analyze`` draws the mode and arming timeline from the heartbeats the bridge believed.

``ucfas-mav fly --connect`` (a subprocess) flies a scripted PX4 on real UDP. Between the
vehicle's own heartbeats the same address (as a router forwarding a third party's frames
would) sends spoofed HEARTBEATs with the vehicle's ids showing it disarmed in POSCTL, with a
MAVLink sequence of their own: the bridge's heartbeat gate refuses them and the flight
completes. ``ucfas-mav analyze --json`` must then show the vehicle armed throughout its
flight, and the spoofed heartbeats apart, every one of them counted as refused."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

from support.fake_vehicle import FakeVehicle, mavlink
from support.ports import PYTHON, REPO, free_udp_port

from ucfas_mav.log.reader import open_log

ENV = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"}
CONFIG = (
    "mass_kg = 0.625\ngravity_mps2 = 9.8\ninertia_kgm2 = [0.0019005, 0.0019536, 0.0036894]\n"
    "thrust_min_n = 0.0\nthrust_max_n = 12.25\ntorque_max_nm = [0.5, 0.5, 0.5]\n"
)
_POSCTL = 3 << 16  # PX4 main mode POSCTL in custom_mode
_SPOOF_STATUS = mavlink.MAV_STATE_EMERGENCY  # the vehicle never shows it: the spoofer's mark


class _SpoofedVehicle(FakeVehicle):
    """The scripted PX4 (its frames numbered by one sequence counter, as a PX4 link's); each
    of its heartbeats is followed, once it is armed, by a spoofed one (disarmed, POSCTL) from
    the same socket with a sequence counter of its own."""

    def __init__(self, client_port: int) -> None:
        self.spoofer = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.spoofer.seq = 128  # far from the vehicle's own numbers
        self.spoofed = 0
        super().__init__(client_port, bundled=False, offboard_needs_stream_s=0.2)

    def _send(self, msg: object) -> None:
        super()._send(msg)
        self.mav.seq = (self.mav.seq + 1) % 256  # one counter for all its frames, as PX4's link

    def _heartbeat(self) -> None:
        super()._heartbeat()
        if self.armed:
            msg = self.spoofer.heartbeat_encode(
                mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4,
                mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, _POSCTL, _SPOOF_STATUS,
            )
            self.sock.sendto(msg.pack(self.spoofer), self.client)
            self.spoofed += 1


def test_timeline_shows_what_the_bridge_believed(tmp_path: Path) -> None:
    cfg = tmp_path / "vehicle.toml"
    cfg.write_text(CONFIG)
    port = free_udp_port()
    fake = _SpoofedVehicle(port)
    try:
        fly = subprocess.run(
            [PYTHON, "-m", "ucfas_mav", "fly", "--connect", f"udpin:127.0.0.1:{port}", "--autopilot", "px4",
             "--config", str(cfg), "--trajectory", "hover", "--duration", "15", "--json", "--logs",
             str(tmp_path / "logs")],
            cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=300,
        )
    finally:
        fake.close()
    assert fly.returncode == 0, fly.stderr
    log_path = json.loads(fly.stdout)["log"]
    with open_log(log_path) as log:
        rx = [m.json() for m in log.iter_messages("/mavlink/rx/HEARTBEAT")]
    spoofed_in_log = sum(1 for m in rx if m["system_status"] == _SPOOF_STATUS)
    assert spoofed_in_log >= 5, f"the spoofer was not heard enough ({spoofed_in_log}, sent {fake.spoofed})"

    out = tmp_path / "report"
    res = subprocess.run([PYTHON, "-m", "ucfas_mav", "analyze", "--json", "--out", str(out), log_path],
                         cwd=tmp_path, env=ENV, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    a = json.loads(res.stdout)
    a = a[0] if isinstance(a, list) else a
    assert a["heartbeat_verdicts"] is True
    modes = a["modes"]
    assert modes and all(m["system_status"] != _SPOOF_STATUS for m in modes), modes
    # the vehicle's own story: disarmed, then armed (offboard) until it landed and disarmed
    arming = [m["armed"] for m in modes]
    assert arming.count(True) >= 1
    first_armed = arming.index(True)
    last_armed = len(arming) - 1 - arming[::-1].index(True)
    assert all(arming[first_armed:last_armed + 1]), modes  # no disarm in between
    assert not any(m["custom_mode"] == _POSCTL for m in modes), modes
    # the spoofer's heartbeats apart, every one counted
    refused = a["refused_modes"]
    spoofed_refused = [m for m in refused if m["system_status"] == _SPOOF_STATUS]
    assert all(not m["armed"] and m["custom_mode"] == _POSCTL for m in spoofed_refused)
    assert sum(m["heartbeats"] for m in spoofed_refused) == spoofed_in_log
    # besides: at most the vehicle's last heartbeats, still waiting for the gate's next frame
    # when the bridge stopped listening
    assert 0 <= a["refused_heartbeats"] - spoofed_in_log <= 3, refused
    html = (out / "report.html").read_text()
    assert "Refused heartbeats" in html and f"{a['refused_heartbeats']} heartbeats" in html
