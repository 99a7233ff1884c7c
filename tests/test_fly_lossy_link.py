"""``fly`` through the bundled vehicle's lossy link (real subprocesses, real UDP): the options
reach the vehicle and are checked."""

from __future__ import annotations

import json
import os
import subprocess
from pathlib import Path

import pytest
from conftest import PYTHON, REPO

ENV = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}
FLIGHT = ("--trajectory", "circle", "--duration", "2", "--settle", "1", "--no-record")


def _fly(cwd: Path, *args: str) -> dict:
    proc = subprocess.run(
        [PYTHON, "-m", "ucfas_mav", "fly", "--json", *FLIGHT, *args],
        cwd=cwd, env=ENV, capture_output=True, text=True, timeout=120,
    )
    assert proc.stdout.strip(), proc.stderr
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    assert proc.returncode == 0 and out["ok"], (out["message"], proc.stderr)
    return out


@pytest.mark.slow
def test_fly_through_a_delayed_link_completes_in_lockstep(tmp_path: Path) -> None:
    """10 +- 2 ms each way in lockstep: the flight completes, costs accuracy, stays accurate."""
    lossy = _fly(tmp_path, "--link-latency-ms", "10", "--link-jitter-ms", "2", "--link-seed", "3")
    perfect = _fly(tmp_path)
    assert lossy["track_samples"] >= 240
    assert perfect["position_rms_m"] < lossy["position_rms_m"] < 1e-3


def test_fly_refuses_link_options_with_connect_and_bad_values(tmp_path: Path) -> None:
    for args, needle in (
        (("--connect", "udpin:127.0.0.1:0", "--config", "x.toml", "--link-loss", "0.1"), "--connect"),
        (("--link-loss", "7"), "--link-loss"),
        (("--link-seed", "x"), "--link-seed"),
    ):
        proc = subprocess.run([PYTHON, "-m", "ucfas_mav", "fly", "--no-record", *args], cwd=tmp_path,
                              env=ENV, capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, (args, proc.stderr)
        assert needle in proc.stderr and "Traceback" not in proc.stderr
