"""In-process simulation speed: control steps per second (UC-FAS + plant + reference + recording).

Floor: >= 10,000 control steps per second on this machine class. Cases: the
paper's set-up (spiral, UC-FAS, 250 Hz, 1 RK4 substep), with 4 substeps, with every scenario
knob on (noise, gusts, latency, motor lag), and the pieces of one step: ``RigidBody.step``,
one spiral sample and one UC-FAS compute (the rest is the loop's own bookkeeping).

Prints one JSON object (medians over ``--runs`` runs) and a human line.

    python benchmarks/bench_simulation.py [--runs 7] [--seconds 10]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

from _timing import median_us_per_call

from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.gains import UCFASGains
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.rigid_body import RigidBody
from ucfas_mav.core.types import VehicleState
from ucfas_mav.reference.flatness import reference_attitude
from ucfas_mav.reference.trajectories import PaperSpiral
from ucfas_mav.simulation import Scenario, simulate

FLOOR_STEPS_PER_S = 10_000.0
PARAMS = VehicleParams.paper()


def _steps_per_s(seconds: float, runs: int, substeps: int = 1, scenario: Scenario | None = None) -> float:
    spiral = PaperSpiral(duration_s=seconds)
    rates = []
    for i in range(runs + 1):
        controller = UCFASController(PARAMS, UCFASGains.paper())
        t0 = time.perf_counter()
        result = simulate(controller, spiral, PARAMS, physics_substeps=substeps, scenario=scenario)
        wall = time.perf_counter() - t0
        if result.divergence:
            raise RuntimeError(f"benchmark flight diverged: {result.divergence_reason}")
        if i:  # the first run warms up
            rates.append(result.steps / wall)
    return statistics.median(rates)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=7, help="timed runs per case (median reported)")
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run")
    args = parser.parse_args()
    runs, secs = max(1, args.runs), args.seconds

    knobs = Scenario(
        position_noise_std_m=1e-3,
        velocity_noise_std_mps=1e-3,
        euler_noise_std_rad=1e-4,
        rates_noise_std_radps=1e-3,
        drag_nspm=0.1,
        wind_ned_mps=(1.0, 0.0, 0.0),
        gust_std_mps=0.3,
        latency_steps=1,
        motor_time_constant_s=0.02,
        seed=1,
    )
    paper = _steps_per_s(secs, runs)
    sub4 = _steps_per_s(secs, runs, substeps=4)
    all_knobs = _steps_per_s(secs, runs, scenario=knobs)

    inertia = PARAMS.inertia_kgm2
    body = RigidBody(PARAMS.mass_kg, inertia, PARAMS.gravity_mps2)

    def rigid(n: int) -> None:
        step = body.step
        for _ in range(n):
            step(0.004, 6.2, (1e-4, -1e-4, 1e-5))

    spiral = PaperSpiral()

    def sample(n: int) -> None:
        f = spiral.sample
        for k in range(n):
            f(k * 0.004)

    ref = spiral.sample(12.3)
    euler, rates = reference_attitude(ref, PARAMS.gravity_mps2)
    state = VehicleState(12.3, ref.position_ned_m, ref.velocity_ned_mps, euler, rates)
    ctl = UCFASController(PARAMS, UCFASGains.paper())

    def compute(n: int) -> None:
        c = ctl.compute
        for _ in range(n):
            c(state, ref)

    n = 20_000
    rigid_us = median_us_per_call(rigid, n, runs)
    sample_us = median_us_per_call(sample, n, runs)
    compute_us = median_us_per_call(compute, n, runs)
    result = {
        "benchmark": "simulation",
        "unit": "control steps per second (median)",
        "runs": runs,
        "simulated_s_per_run": secs,
        "paper_steps_per_s": round(paper, 1),
        "substeps4_steps_per_s": round(sub4, 1),
        "all_knobs_steps_per_s": round(all_knobs, 1),
        "floor_steps_per_s": FLOOR_STEPS_PER_S,
        "meets_floor": paper >= FLOOR_STEPS_PER_S,
        "realtime_factor_at_250hz": round(paper / 250.0, 1),
        "rigid_body_step_us": round(rigid_us, 2),
        "spiral_sample_us": round(sample_us, 2),
        "ucfas_compute_us": round(compute_us, 2),
        "step_us": round(1e6 / paper, 2),
        "loop_overhead_us": round(1e6 / paper - rigid_us - sample_us - compute_us, 2),
    }
    print(
        f"simulation: {paper:,.0f} steps/s paper set-up (floor {FLOOR_STEPS_PER_S:,.0f}: "
        f"{'ok' if result['meets_floor'] else 'BELOW'}), {sub4:,.0f} with 4 substeps, {all_knobs:,.0f} "
        f"with every knob; RigidBody.step {rigid_us:.1f} us, spiral sample "
        f"{sample_us:.1f} us, UC-FAS {compute_us:.1f} us"
    )
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
