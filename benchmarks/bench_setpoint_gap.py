"""Setpoint-gap benchmark: the longest interval without a setpoint while armed, under load.

Runs ``ucfas-mav fly --realtime`` against the bundled vehicle (recording on) ``--runs`` times
while ``--load`` CPU-burning processes (pure Python busy loops, at normal priority) compete for
the cores, and reports each run's ``max_setpoint_gap_armed_ms`` (host clock, from the ARM
acknowledgement to the disarm; PX4 fails over after COM_OF_LOSS_T = 1 s without one) with the
phase it ended in. The floor: under 100 ms in every run. One run of the loop thread stalling
behind OpenBLAS worker threads used to leave 0.12-0.86 s right after arming.

    python benchmarks/bench_setpoint_gap.py             # 5 runs x 10 s, 2 burners
    python benchmarks/bench_setpoint_gap.py --quick     # 2 runs x 5 s
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
FLOOR_MS = 100.0


def _burn() -> None:
    x = 0
    while True:
        x = (x * 1103515245 + 12345) & 0xFFFFFFFF


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="2 runs of 5 s")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--duration", type=float, default=10.0, help="reference duration per run [s]")
    ap.add_argument("--load", type=int, default=2, help="CPU-burning processes during the runs (default 2)")
    args = ap.parse_args()
    runs, duration = (2, 5.0) if args.quick else (args.runs, args.duration)
    env = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}
    burners = [multiprocessing.Process(target=_burn, daemon=True) for _ in range(args.load)]
    for b in burners:
        b.start()
    results = []
    try:
        for _ in range(runs):
            load = os.getloadavg()[0]
            with tempfile.TemporaryDirectory() as logs:
                proc = subprocess.run(
                    [
                        sys.executable,
                        "-m",
                        "ucfas_mav",
                        "fly",
                        "--json",
                        "--realtime",
                        "--duration",
                        str(duration),
                        "--logs",
                        logs,
                    ],
                    capture_output=True,
                    text=True,
                    env=env,
                    cwd=REPO,
                    timeout=300,
                )
            if not proc.stdout.strip():
                raise SystemExit(f"fly failed ({proc.returncode}): {proc.stderr.strip()[-500:]}")
            out = json.loads(proc.stdout)
            results.append(
                {
                    "ok": out["ok"],
                    "max_setpoint_gap_armed_ms": out["max_setpoint_gap_armed_ms"],
                    "phase": out["max_setpoint_gap_phase"],
                    "setpoint_gaps": out["setpoint_gaps"],
                    "latency_p99_ms": out["latency_p99_ms"],
                    "loadavg": load,
                }
            )
    finally:
        for b in burners:
            b.terminate()
    gaps = [r["max_setpoint_gap_armed_ms"] for r in results]
    figures = {
        "runs": results,
        "load_processes": args.load,
        "median_max_gap_ms": statistics.median(gaps),
        "worst_max_gap_ms": max(gaps),
        "floor_ms": FLOOR_MS,
        "floor_met": max(gaps) < FLOOR_MS and all(r["ok"] for r in results),
    }
    print(json.dumps(figures))
    print(
        f"setpoint gap while armed ({runs} real-time runs, {args.load} burners): median "
        f"{figures['median_max_gap_ms']:.1f} ms, worst {figures['worst_max_gap_ms']:.1f} ms "
        f"(floor {FLOOR_MS:g} ms: {'met' if figures['floor_met'] else 'NOT met'})",
        file=sys.stderr,
    )
    return 0 if figures["floor_met"] else 1


if __name__ == "__main__":
    sys.exit(main())
