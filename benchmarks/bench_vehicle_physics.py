"""Vehicle physics cost: microseconds per ``Plant.step`` (1 kHz physics) and per cascade call.

Budget: the lockstep vehicle must do >= 3,000 control periods per second through
UDP, each period e.g. 4 physics substeps, so a Plant.step must cost a few microseconds up to
about 15 us. Cases: default (ideal) and realistic (lag, drag, gusts) profiles airborne, the
vehicle resting on the ground, ``measured()`` with and without noise, and the flight
controller's position cascade and rate loop.

Prints one JSON object (medians over ``--runs`` runs, us per call) and a human line.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Callable

from _timing import median_us_per_call

from sim_vehicle.config import VehicleConfig
from sim_vehicle.plant import Plant
from ucfas_mav.control.px4_cascade import FlightController, PositionSetpoint

BUDGET_STEP_US = 15.0


def _plant_stepper(profile: str, airborne: bool) -> Callable[[int], None]:
    cfg = VehicleConfig.profile(profile)
    p = Plant(cfg, seed=1)
    p.reset((0.0, 0.0, -1e6 if airborne else 0.0))
    thrust = cfg.weight_n * (1.0 if airborne else 0.5)

    def run(n: int) -> None:
        step = p.step
        for k in range(n):
            # a new command every 4 substeps, as a 250 Hz controller gives
            c = 1e-4 * math.sin(k >> 2)
            step(0.001, thrust, (c, -c, 0.1 * c))

    return run


def _measured(profile: str) -> Callable[[int], None]:
    """One step plus one measured() (the sample is built once per step)."""
    cfg = VehicleConfig.profile(profile)
    p = Plant(cfg, seed=1)
    p.reset((0.0, 0.0, -1e6))
    thrust = cfg.weight_n

    def run(n: int) -> None:
        m = p.measured
        step = p.step
        for _ in range(n):
            step(0.001, thrust, (0.0, 0.0, 0.0))
            m()

    return run


def _cascade(level: str) -> Callable[[int], None]:
    cfg = VehicleConfig()
    p = Plant(cfg)
    p.reset((0.0, 0.0, -2.0))
    fc = FlightController(cfg)
    s = p.state()
    sp = PositionSetpoint((0.5, -0.5, -2.5), yaw_rad=0.3)

    def run(n: int) -> None:
        if level == "position":
            for _ in range(n):
                fc.position_control(0.004, s, sp, s.acceleration_ned_mps2)
        else:
            for _ in range(n):
                fc.rate_control(0.004, s, (0.1, -0.1, 0.05), 6.0)

    return run


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=50_000, help="calls per timed run")
    ap.add_argument("--runs", type=int, default=5, help="timed runs (median reported)")
    args = ap.parse_args(argv)
    n, runs = args.steps, args.runs
    res = {
        "plant_step_default_us": median_us_per_call(_plant_stepper("default", True), n, runs),
        "plant_step_realistic_us": median_us_per_call(_plant_stepper("realistic", True), n, runs),
        "plant_step_on_ground_us": median_us_per_call(_plant_stepper("default", False), n, runs),
        "step_and_measured_exact_us": median_us_per_call(_measured("default"), n // 5, runs),
        "step_and_measured_noisy_us": median_us_per_call(_measured("realistic"), n // 5, runs),
        "position_cascade_us": median_us_per_call(_cascade("position"), n // 5, runs),
        "rate_loop_us": median_us_per_call(_cascade("rate"), n // 5, runs),
    }
    worst = max(res["plant_step_default_us"], res["plant_step_realistic_us"])
    res["budget_step_us"] = BUDGET_STEP_US
    res["budget_ratio"] = worst / BUDGET_STEP_US
    # Physics-only ceiling on lockstep periods per second at 4 substeps per period.
    res["physics_only_periods_per_s"] = 1e6 / (4 * res["plant_step_default_us"])
    print(json.dumps(res))
    print(f"Plant.step {res['plant_step_default_us']:.1f} us (ideal), "
          f"{res['plant_step_realistic_us']:.1f} us (realistic), "
          f"{res['plant_step_on_ground_us']:.1f} us on the ground; step + measured() "
          f"{res['step_and_measured_exact_us']:.1f}/{res['step_and_measured_noisy_us']:.1f} us; cascade "
          f"{res['position_cascade_us']:.1f} us, rate loop {res['rate_loop_us']:.1f} us; "
          f"{'within' if worst <= BUDGET_STEP_US else 'OVER'} the {BUDGET_STEP_US:.0f} us budget")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
