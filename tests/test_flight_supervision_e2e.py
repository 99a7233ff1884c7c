"""Supervision and plausibility over real UDP: the bundled vehicle in real time behind a
delaying proxy, ``ucfas-mav fly --connect`` as a subprocess, the log read back."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
from udp_delay_proxy import DelayProxy, inject

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink
from support.ports import free_udp_port
from support.vehicle_process import start_vehicle

from ucfas_mav.log.reader import open_log

pytestmark = pytest.mark.slow


def _fly_behind_proxy(tmp_path: Path, delay_s: float, jitter_s: float, duration: str, during=None):
    bridge_port = free_udp_port()
    proxy = DelayProxy(bridge_port, delay_s, jitter_s)
    vehicle = start_vehicle(proxy.port)
    stop = threading.Event()
    worker = threading.Thread(target=during, args=(proxy, stop), daemon=True) if during else None
    try:
        if worker is not None:
            worker.start()
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "ucfas_mav",
                "fly",
                "--connect",
                f"udpin:127.0.0.1:{bridge_port}",
                "--duration",
                duration,
                "--json",
                "--logs",
                str(tmp_path),
            ],
            capture_output=True,
            text=True,
            timeout=240,
            cwd=tmp_path,
        )
    finally:
        stop.set()
        vehicle.stop()
        proxy.close()
    assert "Traceback" not in proc.stderr, proc.stderr
    return proc, json.loads(proc.stdout)


def _log_texts(path: str) -> list[str]:
    with open_log(path) as log:
        return [m.json()["message"] for m in log.iter_messages("/foxglove/log")]


@pytest.mark.parametrize(
    "link", [("--link-latency-ms", "50"), ("--link-latency-ms", "27.5", "--link-jitter-ms", "22.5")]
)
def test_delay_beyond_what_the_controller_holds_ends_the_flight_safely(
    tmp_path: Path, link: tuple[str, ...]
) -> None:
    """50 ms each way, or 5-50 ms: the vehicle used to flip during takeoff while the bridge
    flew on and reported "flight complete". Now: exit 3, the reason, hold-level then LAND,
    disarmed. The bundled vehicle's own lossy link, in real time."""
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "ucfas_mav",
            "fly",
            "--realtime",
            *link,
            "--duration",
            "10",
            "--json",
            "--logs",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=240,
        cwd=tmp_path,
    )
    assert "Traceback" not in proc.stderr, proc.stderr
    out = json.loads(proc.stdout)
    assert proc.returncode == 3, proc.stderr
    assert out["ok"] is False and out["exit_code"] == 3
    assert out["message"].startswith("flight supervision: ")
    assert "LAND commanded: landed and disarmed" in out["message"]
    assert "flight complete" not in proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == f"error: {out['message']}"
    texts = _log_texts(out["log"])
    assert any(t.startswith("flight supervision: ") for t in texts)
    assert "hold-level, then LAND commanded: landed and disarmed" in texts
    with open_log(out["log"]) as log:  # the run's metadata says how it ended too
        assert log.run is not None and log.run.exit_code == 3 and log.run.outcome == out["message"]
        assert log.run.abort_reason.startswith("flight supervision: ")


def test_spoofed_far_future_state_is_rejected_and_the_flight_completes(tmp_path: Path) -> None:
    """An ATTITUDE / LOCAL_POSITION_NED pair from the vehicle's ids with a far time_boot_ms
    and a plausible-looking pose, every 0.5 s: plan time must not follow it (it once made the
    bridge disarm 1.5 m up)."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)

    def spoof(proxy: DelayProxy, stop: threading.Event) -> None:
        t_ms = 3_000_000
        while not stop.wait(0.5):
            if proxy.vehicle is None:
                continue
            t_ms += 500
            inject(proxy, mav.attitude_encode(t_ms, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav))
            inject(proxy, mav.local_position_ned_encode(t_ms, 0.0, 0.0, -1.5, 0.0, 0.0, 0.0).pack(mav))

    proc, out = _fly_behind_proxy(tmp_path, 0.0, 0.0, "4", during=spoof)
    assert proc.returncode == 0, proc.stderr
    assert out["ok"] is True
    assert out["counters"]["states_rejected_time_ahead"] >= 10
    assert out["position_rms_m"] < 0.01
    assert any("implausible vehicle state" in t for t in _log_texts(out["log"]))
