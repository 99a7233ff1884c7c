"""Memory over a long flight, short enough for CI: a real 1 kHz lockstep ``ucfas-mav fly``
against the bundled vehicle (recording on), both processes' resident set sampled from
``/proc/PID/status`` while it flies; the growth over the second half of the flight loop (least
squares, per control step) must stay under 100 B per step for each (the per-step lists the
bridge once kept grew about 760 B per step). ``benchmarks/bench_soak.py`` is the long run."""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import pytest
from support.ports import PYTHON, REPO
from support.processes import rss_bytes, vehicle_pid

pytestmark = pytest.mark.slow

ENV = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}
BOUND_BYTES_PER_STEP = 100.0


def _slope(points: list[tuple[float, int]]) -> float:
    n = len(points)
    mx = sum(t for t, _ in points) / n
    my = sum(r for _, r in points) / n
    sxx = sum((t - mx) ** 2 for t, _ in points)
    return sum((t - mx) * (r - my) for t, r in points) / sxx


def test_memory_of_both_processes_is_flat_over_a_1khz_flight(tmp_path: Path) -> None:
    proc = subprocess.Popen(
        [PYTHON, "-m", "ucfas_mav", "fly", "--json", "--quiet", "--rate", "1000", "--trajectory", "circle",
         "--duration", "24", "--settle", "1", "--logs", str(tmp_path)],
        cwd=tmp_path, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    bridge: list[tuple[float, int]] = []
    vehicle: list[tuple[float, int]] = []
    vpid = None
    t0 = time.monotonic()
    while proc.poll() is None and time.monotonic() - t0 < 400:
        now = time.monotonic() - t0
        vpid = vpid or vehicle_pid(proc.pid)
        for samples, pid in ((bridge, proc.pid), (vehicle, vpid)):
            r = rss_bytes(pid)
            if r is not None:
                samples.append((now, r))
        time.sleep(0.1)
    out, err = proc.communicate(timeout=60)
    res = json.loads(out.strip().splitlines()[-1])
    assert proc.returncode == 0 and res["ok"], (res["message"], err[-2000:])
    steps, wall = res["steps"], res["loop_wall_s"]
    assert steps > 20_000
    end = bridge[-1][0]
    for name, samples in (("bridge", bridge), ("vehicle", vehicle)):
        loop = [s for s in samples if s[0] >= end - wall]
        half = loop[len(loop) // 2 :]
        assert len(half) >= 10, (name, len(samples))
        per_step = _slope(half) / (steps / wall)
        assert per_step < BOUND_BYTES_PER_STEP, (name, per_step, half[0], half[-1])
