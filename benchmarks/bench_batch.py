"""Batched simulation throughput: vehicle-steps per second at N = 1,000 vehicles.

``simulate_batch`` flies the paper's spiral with N copies of the paper's vehicle, each from
its own initial error (the shape of a Monte-Carlo sweep), 250 Hz, one RK4 step per control
period, for ``--seconds`` of simulated time. Reports wall-clock and process CPU rates
(CPU time stays meaningful when other jobs share the cores), median over ``--repeats``.
Floor: 300,000 vehicle-steps/s on one core (aim 1,000,000); the scalar simulation does
about 22,000 steps/s.

Prints a human line and one JSON object on a line of its own.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from ucfas_mav.core.params import VehicleParams
from ucfas_mav.feasibility.batch import simulate_batch
from ucfas_mav.reference.trajectories import make_trajectory
from ucfas_mav.simulation import Scenario

FLOOR = 300_000.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--vehicles", type=int, default=1000)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    scs = [
        Scenario(
            initial_position_error_ned_m=tuple(rng.uniform(-0.5, 0.5, 3)),
            initial_euler_error_rad=tuple(rng.uniform(-0.1, 0.1, 3)),
        )
        for _ in range(args.vehicles)
    ]
    params = [VehicleParams.paper()] * args.vehicles
    traj = make_trajectory("spiral")
    walls, cpus = [], []
    steps = 0
    for _ in range(args.repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        res = simulate_batch(traj, params, scs, duration_s=args.seconds)
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
        steps = res.steps
    vs = args.vehicles * steps
    wall_rate, cpu_rate = vs / statistics.median(walls), vs / statistics.median(cpus)
    print(
        f"batched simulation, N = {args.vehicles}: {wall_rate:,.0f} vehicle-steps/s wall, "
        f"{cpu_rate:,.0f}/s CPU (floor {FLOOR:,.0f}/s, aim 1,000,000)"
    )
    print(
        json.dumps(
            {
                "bench": "batch",
                "vehicles": args.vehicles,
                "vehicle_steps_per_s_wall": round(wall_rate),
                "vehicle_steps_per_s_cpu": round(cpu_rate),
                "floor": FLOOR,
                "ratio_cpu": round(cpu_rate / FLOOR, 2),
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
