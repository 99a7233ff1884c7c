"""A bundled-vehicle flight with both sides recorded, as separate processes: the vehicle in
lockstep recording its own side (``sim-vehicle --record``), ``fly --connect`` flying a circle
with body-rate setpoints into ``bridge/`` (the ``analyze --vehicle-log`` tests)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from support.ports import free_udp_port

REPO = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}


def run_cli(*args: str, cwd: Path, timeout: float = 240.0) -> subprocess.CompletedProcess:
    """``python -m ucfas_mav ARGS`` in ``cwd``, output captured."""
    return subprocess.run([sys.executable, "-m", "ucfas_mav", *args], cwd=cwd, env=ENV,
                          capture_output=True, text=True, timeout=timeout)


def recorded_flight(tmp_path: Path, *vehicle_args: str, fly_args: tuple[str, ...] = ()) -> tuple[Path, Path]:
    """Fly 2 s of a circle (rates-thrust); the bridge's MCAP and the vehicle's record."""
    port = free_udp_port()
    vehicle = subprocess.Popen(
        [sys.executable, "-m", "sim_vehicle", *vehicle_args, "--bind-host", "127.0.0.1", "--bind-port", "0",
         "--remote-port", str(port), "--quiet", "--lockstep", "--record", str(tmp_path / "vehicle")],
        env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    try:
        fly = run_cli("fly", "--connect", f"udpin:127.0.0.1:{port}", *fly_args, "--output-mode",
                      "rates-thrust", "--trajectory", "circle", "--duration", "2", "--logs", "bridge",
                      "--json", cwd=tmp_path)
    finally:
        vehicle.terminate()
        _, verr = vehicle.communicate(timeout=30)
    assert fly.returncode == 0, fly.stderr
    assert vehicle.returncode == 0, verr
    (bridge,) = (tmp_path / "bridge").glob("*.mcap")
    (record,) = (tmp_path / "vehicle").glob("*.mcap")
    return bridge, record
