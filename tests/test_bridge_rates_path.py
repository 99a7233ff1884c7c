"""rates-thrust through the bundled vehicle's PX4 rate loop (PX4 default gains), real subprocess and UDP."""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest


def _fly(tmp_path: Path, *args: str) -> dict:
    proc = subprocess.run(
        [sys.executable, "-m", "ucfas_mav", "fly", "--json", "--no-record", "--output-mode", "rates-thrust",
         *args],
        cwd=tmp_path, capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.mark.slow
def test_px4_profile_spiral_through_the_pid_rate_loop_meets_the_floor(tmp_path: Path) -> None:
    res = _fly(tmp_path, "--duration", "10", "--settle", "2")
    assert res["ok"] and res["exit_code"] == 0, res
    # Floor 5 mm RMS after the settle (measured about 0.06 mm here at 250 Hz lockstep).
    assert res["position_rms_m"] < 5e-3, res


@pytest.mark.slow
def test_px4_profile_spiral_over_a_10ms_jittery_link_meets_the_floor(tmp_path: Path) -> None:
    link = ("--link-latency-ms", "10", "--link-jitter-ms", "2")
    res = _fly(tmp_path, "--duration", "6", "--settle", "2", *link)
    assert res["ok"] and res["exit_code"] == 0, res
    # Floor 2 cm RMS (measured about 0.013 mm here: the rate-loop model spans the 20 ms round trip).
    assert res["position_rms_m"] < 2e-2, res


@pytest.mark.slow
def test_ardupilot_profile_spiral_through_arducopters_rate_pids(tmp_path: Path) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    veh = subprocess.Popen(
        [sys.executable, "-m", "sim_vehicle", "--autopilot", "ardupilot", "--lockstep", "--param",
         "GUID_OPTIONS=8", "--bind-port", "0", "--remote-port", str(port), "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
    )
    try:
        res = _fly(tmp_path, "--connect", f"udpin:127.0.0.1:{port}", "--duration", "6", "--settle", "2")
    finally:
        veh.terminate()
        veh.wait(10)
    assert res["ok"] and res["exit_code"] == 0, res
    # ArduCopter's default ATC_RAT_* gains; the bridge sends ideal-loop rates there (measured 0.18 mm).
    assert res["position_rms_m"] < 5e-3, res
