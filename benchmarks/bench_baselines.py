"""Controller cost and benchmark throughput: us per ``compute`` call, s per bench run.

Cases: ``compute`` of UC-FAS, the geometric baseline and the PX4-style cascade on a
state near the spiral (medians over ``--runs`` runs of ``--calls`` calls, us per call,
ratio to UC-FAS); and the wall time of one in-process bench run (UC-FAS and cascade on
the spiral, ``--duration`` simulated seconds, serial), with the ratio simulated/wall.

Budget: a controller must leave room in a 250 Hz-1 kHz loop (well under 1 ms per call).

Prints a human summary and one JSON object on the last line.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from ucfas_mav.bench import BenchCase, make_controller, run_case
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.types import VehicleState
from ucfas_mav.reference.trajectories import PaperSpiral

BUDGET_COMPUTE_US = 1000.0


def _compute_us(name: str, calls: int, runs: int) -> float:
    params = VehicleParams.paper()
    ctl = make_controller(name, params)
    traj = PaperSpiral()
    refs = [traj.sample(0.004 * k) for k in range(calls)]
    states = [
        VehicleState(
            r.time_s,
            (r.position_ned_m[0] + 0.01, r.position_ned_m[1], r.position_ned_m[2]),
            r.velocity_ned_mps,
            (0.01, -0.02, r.yaw_rad + 0.01),
            (0.01, 0.0, 0.02),
        )
        for r in refs
    ]
    samples = []
    for _ in range(runs + 1):  # the first run warms up
        ctl.reset()
        t0 = time.perf_counter()
        for s, r in zip(states, refs):
            ctl.compute(s, r)
        samples.append((time.perf_counter() - t0) / calls * 1e6)
    return statistics.median(samples[1:])


def _run_wall_s(name: str, duration_s: float, runs: int) -> float:
    case = BenchCase(name, "spiral", VehicleParams.paper(), duration_s=duration_s, settle_s=duration_s / 2)
    samples = []
    for _ in range(runs):
        r = run_case(case)
        if r.status != "ok":
            raise SystemExit(f"bench run {name} failed: {r.error or r.divergence_reason}")
        samples.append(r.wall_s)
    return statistics.median(samples)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000, help="compute calls per run (default 2000)")
    parser.add_argument("--runs", type=int, default=5, help="runs per case, median taken (default 5)")
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds per bench run")
    args = parser.parse_args()
    compute = {n: _compute_us(n, args.calls, args.runs) for n in ("ucfas", "geometric", "cascade")}
    wall = {n: _run_wall_s(n, args.duration, max(1, args.runs // 2)) for n in ("ucfas", "cascade")}
    result = {
        "benchmark": "baselines",
        "compute_us": compute,
        "compute_ratio_to_ucfas": {n: compute[n] / compute["ucfas"] for n in compute},
        "compute_budget_us": BUDGET_COMPUTE_US,
        "within_budget": all(v < BUDGET_COMPUTE_US for v in compute.values()),
        "bench_run_wall_s": wall,
        "bench_run_realtime_factor": {n: args.duration / w for n, w in wall.items()},
        "duration_s": args.duration,
        "calls": args.calls,
        "runs": args.runs,
    }
    print(
        "compute per call: "
        + ", ".join(f"{n} {v:.1f} us ({v / compute['ucfas']:.2f}x)" for n, v in compute.items())
        + "; bench run of "
        + f"{args.duration:g} s: "
        + ", ".join(f"{n} {w:.2f} s ({args.duration / w:.0f}x real time)" for n, w in wall.items())
    )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
