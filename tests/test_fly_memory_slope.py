"""Memory over a long flight, short enough for CI: a real 1 kHz lockstep ``ucfas-mav fly``
against the bundled vehicle (recording on), both processes' resident set sampled from
``/proc/PID/status`` while it flies; what the second half of the flight keeps must stay under
100 B per control step for each (the per-step lists the bridge once kept grew about 760 B
per step). What is kept: the resident set at the end (the recorder closed, its queue
drained) against the resident set at the start of the second half. Not a fit over the flight
itself: on a loaded machine the recorder's writer process (nice +10) falls behind, and the
bridge's bounded queue holds the items meanwhile and gives the memory back as it drains;
that is a buffer, not a leak. ``benchmarks/bench_soak.py`` is the long run."""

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


def _kept_per_step(points: list[tuple[float, int]], steps_per_s: float) -> float:
    """Bytes per step kept from the first five samples to the last five (medians)."""
    first = sorted(r for _, r in points[:5])[2]
    last = sorted(r for _, r in points[-5:])[2]
    return (last - first) / ((points[-1][0] - points[0][0]) * steps_per_s)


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
        per_step = _kept_per_step(half, steps / wall)
        peak = max(half, key=lambda s: s[1])
        assert per_step < BOUND_BYTES_PER_STEP, (name, per_step, half[0], peak, half[-1])
