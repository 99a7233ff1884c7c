"""Soak benchmark: the bridge's memory over a long 1 kHz lockstep flight.

Runs the real ``ucfas-mav fly --rate 1000`` against the bundled vehicle (recording on) for
``--duration`` s of reference (default 240 s: about 250,000 control steps) and samples the
bridge process's and the bundled vehicle process's resident set sizes (``VmRSS`` of
``/proc/PID/status``; the recorder's writer process excluded) every ``--sample-s`` of wall time.

Reported: RSS at start of the flight, at its end, the growth rate over the second half of the
flight (least squares, in bytes per control step and MB per hour of 1 kHz flight) and the RSS
that rate extrapolates to after one hour of 1 kHz flight (3.6 million steps), for each
process. The floor: under 100 B per step for both (the per-step lists this replaces grew by
about 760 B per step, 2.7 GB per hour). The first seconds of tracking are not flat by design:
the tracking metrics keep the samples of the settling window (``--settle``, 10 s: 1.1 MB at
1 kHz) for a run that ends inside it, and drop them when the window opens; the second half of
the flight lies past it. A linear fit over minutes cannot prove flatness over an hour (a slow
leak below the sampling noise, a late allocation); it bounds the rate it can see.

    python benchmarks/bench_soak.py             # 240 s of reference at 1 kHz
    python benchmarks/bench_soak.py --quick     # 40 s
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "tests"))
from support.processes import rss_bytes, vehicle_pid  # noqa: E402

FLOOR_BYTES_PER_STEP = 100.0
RATE_HZ = 1000.0


def growth(samples: list[tuple[float, int]], wall_s: float, steps: int) -> dict[str, float | None]:
    """RSS figures of one process over the flight loop (the last ``wall_s`` of ``samples``)."""
    if not samples:
        return {"rss_flight_start_mb": None, "rss_flight_end_mb": None, "rss_max_mb": None,
                "growth_bytes_per_step": float("nan"), "growth_mb_per_hour_1khz": float("nan"),
                "rss_extrapolated_1h_mb": float("nan")}
    end = samples[-1][0]
    loop = [s for s in samples if s[0] >= end - wall_s] or samples
    half = loop[len(loop) // 2 :]
    per_step = slope([(t, float(r)) for t, r in half]) / (steps / wall_s)
    hour_steps = 3600.0 * RATE_HZ
    rss_end = loop[-1][1]
    return {
        "rss_flight_start_mb": loop[0][1] / 1e6,
        "rss_flight_end_mb": rss_end / 1e6,
        "rss_max_mb": max(r for _, r in samples) / 1e6,
        "growth_bytes_per_step": per_step,
        "growth_mb_per_hour_1khz": per_step * hour_steps / 1e6,
        "rss_extrapolated_1h_mb": (rss_end + per_step * max(hour_steps - steps, 0)) / 1e6,
    }


def slope(points: list[tuple[float, float]]) -> float:
    n = len(points)
    if n < 2:
        return float("nan")
    mx = sum(p[0] for p in points) / n
    my = sum(p[1] for p in points) / n
    sxx = sum((p[0] - mx) ** 2 for p in points)
    return sum((p[0] - mx) * (p[1] - my) for p in points) / sxx if sxx > 0 else float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="40 s of reference")
    ap.add_argument("--duration", type=float, default=240.0, help="reference duration [s] (default 240)")
    ap.add_argument("--sample-s", type=float, default=1.0, help="RSS sampling interval [s] (default 1)")
    args = ap.parse_args()
    duration = 40.0 if args.quick else args.duration
    load_before = os.getloadavg()[0]
    env = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}
    with tempfile.TemporaryDirectory() as logs:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "ucfas_mav",
                "fly",
                "--json",
                "--quiet",
                "--rate",
                str(RATE_HZ),
                "--duration",
                str(duration),
                "--logs",
                logs,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
            cwd=REPO,
        )
        samples: list[tuple[float, int]] = []
        vsamples: list[tuple[float, int]] = []
        vpid: int | None = None
        t0 = time.monotonic()
        while proc.poll() is None:
            now = time.monotonic() - t0
            rss = rss_bytes(proc.pid)
            if rss is not None:
                samples.append((now, rss))
            if vpid is None:
                vpid = vehicle_pid(proc.pid)
            vrss = rss_bytes(vpid) if vpid is not None else None
            if vrss is not None:
                vsamples.append((now, vrss))
            time.sleep(args.sample_s)
        out, err = proc.communicate()
    if proc.returncode != 0 or not out.strip():
        raise SystemExit(f"fly failed ({proc.returncode}): {err.strip()[-500:]}")
    result = json.loads(out)
    steps = result["steps"]
    wall = result["loop_wall_s"]
    bridge = growth(samples, wall, steps)
    vehicle = growth(vsamples, wall, steps)
    per_step = bridge["growth_bytes_per_step"]
    v_per_step = vehicle["growth_bytes_per_step"]
    figures = {
        "duration_s": duration,
        "steps": steps,
        "steps_per_s": steps / wall,
        **bridge,
        "vehicle": vehicle,
        "floor_bytes_per_step": FLOOR_BYTES_PER_STEP,
        "floor_met": per_step < FLOOR_BYTES_PER_STEP and v_per_step < FLOOR_BYTES_PER_STEP,
        "samples": [(round(t, 1), round(r / 1e6, 2)) for t, r in samples],
        "vehicle_samples": [(round(t, 1), round(r / 1e6, 2)) for t, r in vsamples],
        "flight_ok": result["ok"],
        "loadavg_before_after": [load_before, os.getloadavg()[0]],
    }
    print(json.dumps(figures))
    for name, g in (("bridge", bridge), ("vehicle", vehicle)):
        print(
            f"soak {name}: {steps} steps at {steps / wall:.0f}/s; RSS {g['rss_flight_start_mb']:.1f} -> "
            f"{g['rss_flight_end_mb']:.1f} MB; growth {g['growth_bytes_per_step']:.1f} B/step "
            f"({g['growth_mb_per_hour_1khz']:.1f} MB per 1 kHz hour); 1 h extrapolated "
            f"{g['rss_extrapolated_1h_mb']:.0f} MB",
            file=sys.stderr,
        )
    print(
        f"soak: floor {FLOOR_BYTES_PER_STEP:g} B/step for both processes: "
        f"{'met' if figures['floor_met'] else 'NOT met'}",
        file=sys.stderr,
    )
    return 0 if figures["floor_met"] else 1


if __name__ == "__main__":
    sys.exit(main())
