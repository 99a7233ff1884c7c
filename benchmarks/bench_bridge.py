"""Bridge benchmark: end-to-end ``ucfas-mav fly`` against the bundled vehicle.

Measures, each by running the real command (vehicle subprocess, UDP, recording on):

* lockstep: control steps per second end to end (median of ``--runs``), floor 1,500/s
  (so the 100 s spiral at 250 Hz takes under 17 s);
* real time at 250 Hz and at 1 kHz for ``--realtime-s`` of reference (default 60 s):
  state-received-to-setpoint-sent latency p50 / p99 (floor: p99 < 1 ms) and missed
  periods (states that waited over half a period unanswered until a newer one came;
  floor: none). Also reported: ``superseded_states`` (states the vehicle delivered in one
  burst with a newer one: its batching, only the newest is answered), ``setpoint_gaps``
  (periods without a setpoint on the host clock, whatever the cause) and ``state_gaps``
  (periods missing in the vehicle's own state stream).

The bundled vehicle sends each period's state group in its own datagram at its deadline
(``sim_vehicle.server``, real time), so ``superseded_states`` there are states the bridge
read late together with the next one (its own lateness, not the vehicle's batching):
``unanswered_states`` = missed + superseded is reported beside the floor's ``missed``.
``loadavg`` is the 1-minute load average before and after each run (the machine is shared).

Prints one JSON object (stdout) and a human line (stderr)::

    python benchmarks/bench_bridge.py            # full: 3 x 100 s lockstep, 2 x 60 s real time
    python benchmarks/bench_bridge.py --quick    # 1 x 20 s lockstep, 2 x 10 s real time
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
FLOOR_STEPS_PER_S = 1500.0
FLOOR_P99_MS = 1.0


def fly(*args: str, logs: Path, timeout: float) -> dict:
    env = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}
    proc = subprocess.run(
        [sys.executable, "-m", "ucfas_mav", "fly", "--json", "--logs", str(logs), *args],
        capture_output=True,
        text=True,
        env=env,
        timeout=timeout,
        cwd=REPO,
    )
    if proc.returncode != 0 or not proc.stdout.strip():
        raise SystemExit(f"fly {' '.join(args)} failed ({proc.returncode}): {proc.stderr.strip()[-500:]}")
    return json.loads(proc.stdout)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short runs (smoke test of the benchmark)")
    ap.add_argument("--runs", type=int, default=None, help="lockstep runs (default 3, quick 1)")
    ap.add_argument(
        "--lockstep-s", type=float, default=None, help="lockstep reference length [s] (default 100)"
    )
    ap.add_argument(
        "--realtime-s", type=float, default=None, help="real-time reference length [s] (default 60)"
    )
    args = ap.parse_args()
    runs = args.runs or (1 if args.quick else 3)
    lock_s = args.lockstep_s or (20.0 if args.quick else 100.0)
    rt_s = args.realtime_s or (10.0 if args.quick else 60.0)
    with tempfile.TemporaryDirectory(prefix="bench_bridge_") as tmp:
        logs = Path(tmp)
        lock = [fly("--duration", str(lock_s), logs=logs, timeout=600) for _ in range(runs)]
        realtime = {}
        for rate in (250, 1000):
            load0 = os.getloadavg()[0]
            r = fly(
                "--realtime", "--rate", str(rate), "--duration", str(rt_s), logs=logs, timeout=rt_s * 3 + 120
            )
            realtime[str(rate)] = {
                "loadavg": [load0, os.getloadavg()[0]],
                "unanswered_states": r["missed_periods"] + r["superseded_states"],
                "latency_p50_ms": r["latency_p50_ms"],
                "latency_p99_ms": r["latency_p99_ms"],
                "latency_max_ms": r["latency_max_ms"],
                "compute_p99_ms": r["compute_p99_ms"],
                "missed_periods": r["missed_periods"],
                "state_gaps": r["state_gaps"],
                "superseded_states": r["superseded_states"],
                "setpoint_gaps": r["setpoint_gaps"],
                "steps": r["steps"],
                "loop_wall_s": r["loop_wall_s"],
                "position_rms_m": r["position_rms_m"],
            }
    sps = [r["steps_per_s"] for r in lock]
    median_sps = statistics.median(sps)
    result = {
        "benchmark": "bridge",
        "lockstep": {
            "reference_s": lock_s,
            "runs": runs,
            "steps_per_s_median": median_sps,
            "steps_per_s": sps,
            "steps": [r["steps"] for r in lock],
            "loop_wall_s": [r["loop_wall_s"] for r in lock],
            "position_rms_m": [r["position_rms_m"] for r in lock],
            "ratio_to_floor": median_sps / FLOOR_STEPS_PER_S,
        },
        "realtime": {"reference_s": rt_s, **realtime},
        "floors": {
            "lockstep_steps_per_s": FLOOR_STEPS_PER_S,
            "latency_p99_ms": FLOOR_P99_MS,
            "missed_periods": 0,
        },
        "pass": {
            "lockstep_steps_per_s": median_sps >= FLOOR_STEPS_PER_S,
            **{f"realtime_{k}_p99": v["latency_p99_ms"] < FLOOR_P99_MS for k, v in realtime.items()},
            **{f"realtime_{k}_missed": v["missed_periods"] == 0 for k, v in realtime.items()},
        },
    }
    print(json.dumps(result))
    rt = ", ".join(
        f"{k} Hz p50 {v['latency_p50_ms']:.3f} / p99 {v['latency_p99_ms']:.3f} ms, "
        f"missed {v['missed_periods']} (unanswered {v['unanswered_states']}, "
        f"state gaps {v['state_gaps']}, load {v['loadavg'][0]:.1f}-{v['loadavg'][1]:.1f})"
        for k, v in realtime.items()
    )
    print(
        f"bridge: lockstep {median_sps:.0f} steps/s (floor {FLOOR_STEPS_PER_S:.0f}, "
        f"x{median_sps / FLOOR_STEPS_PER_S:.2f}); "
        f"real time {rt}",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
