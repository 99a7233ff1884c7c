"""Membership decisions per second: is a start inside the paper's region of exponential attraction?

The stabilisation problem of the paper (reference at rest) with the paper's gains on the
paper's vehicle (bounds from ``derive_bounds``, 35 deg, 3 rad/s, 30 ms motor lag): batches of
``--batch`` random initial errors, decided by ``FeasibilityProblem.decide``, median over
``--repeats`` batches. Reports wall-clock and process CPU time per decision (CPU time stays
meaningful when other jobs share the cores); floor: 10,000 decisions/s on one core. Also
the tracking problem on the paper's 100 s spiral (5,152-point grid): the once-per-reference
precomputation (the tail certificate, the coarse grid's reference hulls, and the same for the
refined problem, built by a first batch of 200 starts), then ``--tracking-batch`` random starts
decided at once, median over ``--repeats`` batches.

Prints a human line and one JSON object on a line of its own.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from ucfas_mav.core.gains import UCFASGains
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.feasibility.bounds import derive_bounds
from ucfas_mav.feasibility.membership import FeasibilityProblem
from ucfas_mav.reference.trajectories import make_trajectory

FLOOR_PER_S = 10_000.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=20_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--tracking-batch", type=int, default=2_000)
    args = ap.parse_args()
    params = VehicleParams.paper()
    bounds = derive_bounds(params, motor_time_constant_s=0.03)
    problem = FeasibilityProblem(bounds, UCFASGains.paper(), params.gravity_mps2)
    rng = np.random.default_rng(0)
    scale = np.array([0.5, 1.0, 1.0, 1.0, 0.3, 1.0, 2.0, 8.0, 0.3, 1.0, 2.0, 8.0])
    walls, cpus, feasible, unproven = [], [], [], []
    for _ in range(args.repeats):
        e0 = rng.uniform(-1.0, 1.0, size=(args.batch, 12)) * scale
        w0, c0 = time.perf_counter(), time.process_time()
        res = problem.decide(e0)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
        feasible.append(float(res.feasible.mean()))
        unproven.append(float((res.status == 2).mean()))
    wall_rate = args.batch / statistics.median(walls)
    cpu_rate = args.batch / statistics.median(cpus)
    spiral = FeasibilityProblem(bounds, UCFASGains.paper(), params.gravity_mps2, make_trajectory("spiral"))
    c0 = time.process_time()
    # builds the reference's tail certificate and coarse hulls, and the refined problem's (a few of these
    # starts are left unproven on the first grid)
    spiral.decide(rng.uniform(-1.0, 1.0, size=(200, 12)) * scale * 0.5)
    precompute_s = time.process_time() - c0
    twalls, tcpus, tfeasible, tunproven = [], [], [], []
    for _ in range(args.repeats):
        e0 = rng.uniform(-1.0, 1.0, size=(args.tracking_batch, 12)) * scale * 0.5
        w0, c0 = time.perf_counter(), time.process_time()
        res = spiral.decide(e0)
        twalls.append(time.perf_counter() - w0)
        tcpus.append(time.process_time() - c0)
        tfeasible.append(float(res.feasible.mean()))
        tunproven.append(float((res.status == 2).mean()))
    t_wall_rate = args.tracking_batch / statistics.median(twalls)
    t_cpu_rate = args.tracking_batch / statistics.median(tcpus)
    print(f"membership: {wall_rate:,.0f} decisions/s wall, {cpu_rate:,.0f}/s CPU "
          f"(floor {FLOOR_PER_S:,.0f}/s; grid {problem.times_s.size} points; "
          f"{statistics.median(feasible):.0%} of the draws feasible, "
          f"{statistics.median(unproven):.1%} unproven "
          f"after {problem.refine} refinement(s)); "
          f"tracking on the 100 s spiral: {t_wall_rate:,.0f} decisions/s wall, {t_cpu_rate:,.0f}/s CPU "
          f"after {precompute_s:.2f} s CPU once per reference ({statistics.median(tfeasible):.0%} feasible, "
          f"{statistics.median(tunproven):.1%} unproven)")
    print(json.dumps({
        "bench": "membership",
        "decisions_per_s_wall": round(wall_rate),
        "decisions_per_s_cpu": round(cpu_rate),
        "floor_per_s": FLOOR_PER_S,
        "ratio_cpu": round(cpu_rate / FLOOR_PER_S, 2),
        "grid_points": int(problem.times_s.size),
        "feasible_fraction": statistics.median(feasible),
        "unproven_fraction": statistics.median(unproven),
        "refinements": problem.refine,
        "tracking_decisions_per_s_wall": round(t_wall_rate),
        "tracking_decisions_per_s_cpu": round(t_cpu_rate),
        "tracking_precompute_cpu_s": round(precompute_s, 3),
        "tracking_feasible_fraction": statistics.median(tfeasible),
        "tracking_unproven_fraction": statistics.median(tunproven),
        "tracking_grid_points": int(spiral.times_s.size),
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
