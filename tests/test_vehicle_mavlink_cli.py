"""The vehicle CLI as a user runs it: --record (MCAP via the recorder), --connection URL, --config."""

from __future__ import annotations

import base64
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from conftest import REPO, free_udp_port
from pymavlink import mavutil
from support.vehicle_process import Lockstep, M

from sim_vehicle.config import VehicleConfig


def test_record_writes_a_finished_mcap_with_both_directions(vehicle, tmp_path: Path) -> None:
    from ucfas_mav.log.format import Direction
    from ucfas_mav.log.reader import LogFile

    logs = tmp_path / "logs"
    proc, client = vehicle("--lockstep", "--record", str(logs))
    ls = Lockstep(client)
    ls.start()
    ls.run(25)
    bad = bytearray(client.mav.heartbeat_encode(18, 8, 0, 0, 4, 3).pack(client.mav))
    bad[-1] ^= 0xFF  # a bad CRC: refused by the vehicle, recorded as rejected
    client.conn.write(bytes(bad))
    ls.run(25)
    assert proc.stop(sig=signal.SIGINT) == 0
    files = list(logs.glob("*_sim-vehicle.mcap"))
    assert len(files) == 1
    log = LogFile(files[0])
    assert log.finished
    tx = list(log.iter_frames(Direction.TX))
    rx = list(log.iter_frames(Direction.RX))
    assert sum(f.name == "ATTITUDE" for f in tx) >= 51
    assert sum(f.name == "SET_ACTUATOR_CONTROL_TARGET" for f in rx) == 50
    # Byte-exact: the recorded ATTITUDE frames are the ones the client received.
    got = {bytes(m.get_msgbuf()) for m in ls.received if m.get_type() == "ATTITUDE"}
    rec = {f.raw for f in tx if f.name == "ATTITUDE"}
    assert got and got <= rec
    (rejected,) = [m.json() for m in log.iter_messages("/mavlink/rejected")]
    assert rejected["dir"] == "rx" and "crc" in rejected["reason"].lower()
    assert base64.b64decode(rejected["bytes_b64"]) == bytes(bad)
    assert bytes(bad) not in {f.raw for f in rx}


def test_connection_url_and_config_file(tmp_path: Path) -> None:
    cfg = tmp_path / "heavy.toml"
    VehicleConfig().with_(mass_kg=0.9).save_toml(cfg)
    port = free_udp_port()
    env = dict(os.environ, MAVLINK20="1", PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "sim_vehicle",
            "--connection",
            f"udpin:127.0.0.1:{port}",
            "--config",
            str(cfg),
            "--quiet",
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    conn = None
    try:
        line = proc.stdout.readline() if proc.stdout else ""
        assert line.strip() == f"sim-vehicle: listening on connection udpin:127.0.0.1:{port}"
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        deadline = time.monotonic() + 10
        mass = None
        while time.monotonic() < deadline and mass is None:
            conn.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            conn.mav.param_request_read_send(1, 1, b"UCF_MASS", -1)
            m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if m is not None and m.param_id == "UCF_MASS":
                mass = m.param_value
        assert mass is not None and abs(mass - 0.9) < 1e-6
        assert conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3) is not None
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            assert proc.wait(10) == 0
        finally:
            if proc.poll() is None:
                proc.kill()
            if conn is not None:
                conn.close()


def test_record_into_a_file_path_is_a_clear_error(tmp_path: Path) -> None:
    not_dir = tmp_path / "file.txt"
    not_dir.write_text("x")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run(
        [sys.executable, "-m", "sim_vehicle", "--bind-port", "0", "--record", str(not_dir)],
        capture_output=True,
        text=True,
        env=env,
        timeout=30,
    )
    assert r.returncode == 2 and r.stderr.startswith("error: --record") and "Traceback" not in r.stderr
