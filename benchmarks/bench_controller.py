"""UC-FAS controller step time: median microseconds per ``UCFASController.compute`` call.

Realistic inputs: the states and reference samples of a closed-loop flight of a helix
with a yaw wave (sim_vehicle's RigidBody at 250 Hz), replayed in order, so every call
does the full law (no guard, no saturation). Reports the median over ``--repeats``
blocks of ``--calls`` calls, for the plain law, with integral action, with the disturbance
observer (floor 25 us), with the observer and a known motor lag and delay (the compensated
path; no floor), plus the guard (fallback) path. Floor: 20 us per call on this machine class. Also
reports thread CPU time per call, which stays meaningful when other jobs share the cores.

Prints a human line and one JSON object on a line of its own.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time

from ucfas_mav.control.observer import DisturbanceObserver
from ucfas_mav.control.ucfas import IntegralAction, UCFASController
from ucfas_mav.core.frames import euler_zyx_to_quat
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.rigid_body import RigidBody, RigidBodyState
from ucfas_mav.core.types import Limit, ReferenceSample, VehicleState
from ucfas_mav.reference.trajectories import Helix

FLOOR_US = 20.0
OBSERVER_FLOOR_US = 25.0


#: Radius 1 m, 0.5 rad/s, climbing 0.1 m/s (NED), yaw 0.3 sin(0.4 t).
HELIX = Helix(
    center_ned_m=(0.0, 0.0, -1.5),
    radius_m=1.0,
    angular_rate_radps=0.5,
    climb_rate_mps=0.1,
    yaw_amplitude_rad=0.3,
    yaw_frequency_hz=0.4 / (2.0 * math.pi),
    duration_s=1e6,
)


def flight(n: int) -> list[tuple[VehicleState, ReferenceSample]]:
    """(state, reference) pairs of an n-step closed-loop flight from a small initial error."""
    params = VehicleParams.paper()
    ctrl = UCFASController(params)
    rb = RigidBody(
        params.mass_kg,
        params.inertia_kgm2,
        params.gravity_mps2,
        RigidBodyState(
            (1.2, 0.2, -1.3), (0.0, 0.0, 0.0), euler_zyx_to_quat(0.02, -0.02, 0.1), (0.0, 0.0, 0.0)
        ),
    )
    dt = 0.004
    pairs = []
    for k in range(n):
        st = rb.state
        s = st.vehicle_state(k * dt)
        r = HELIX.sample(k * dt)
        out = ctrl.compute(s, r)
        if out.limits != Limit.NONE:
            raise SystemExit(f"bench flight left the unsaturated domain at step {k}: {out.limits!r}")
        pairs.append((s, r))
        rb.step(dt, out.command.thrust_n, out.command.torque_frd_nm)
    return pairs


def time_blocks(ctrl: UCFASController, pairs, repeats: int) -> tuple[list[float], list[float]]:
    """Per-call microseconds of each block (one pass over ``pairs``): wall clock and thread CPU time.

    On a shared machine the CPU time excludes the time the thread waited for a core.
    """
    compute = ctrl.compute
    clock, cpu = time.perf_counter_ns, time.thread_time_ns
    wall_us, cpu_us = [], []
    for _ in range(repeats):
        ctrl.reset()
        c0, t0 = cpu(), clock()
        for s, r in pairs:
            compute(s, r)
        t1, c1 = clock(), cpu()
        wall_us.append((t1 - t0) / len(pairs) / 1000.0)
        cpu_us.append((c1 - c0) / len(pairs) / 1000.0)
    return wall_us, cpu_us


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=2000, help="calls per timed block")
    ap.add_argument("--repeats", type=int, default=20, help="timed blocks (median reported)")
    args = ap.parse_args(argv)
    if args.calls < 1 or args.repeats < 1:
        print("error: --calls and --repeats must be >= 1", file=sys.stderr)
        return 2
    params = VehicleParams.paper()
    pairs = flight(args.calls)
    guard_state = VehicleState(0.0, (0.0, 0.0, -2.0), (0.0, 0.0, 0.0), (1.56, 0.0, 0.0), (0.0, 0.0, 0.0))
    guard_pairs = [(guard_state, pairs[0][1])] * args.calls
    results = {}
    for name, ctrl, data in (
        ("ucfas", UCFASController(params), pairs),
        ("ucfas_integral", UCFASController(params, integral=IntegralAction()), pairs),
        ("ucfas_observer", UCFASController(params, observer=DisturbanceObserver()), pairs),
        ("ucfas_observer_lag_delay", UCFASController(
            params.with_(motor_time_constant_s=0.03, command_latency_s=0.008), observer=DisturbanceObserver()
        ), pairs),
        ("ucfas_guard_fallback", UCFASController(params), guard_pairs),
    ):
        time_blocks(ctrl, data[: min(200, len(data))], 3)  # warm-up
        blocks, cpu_blocks = time_blocks(ctrl, data, args.repeats)
        results[name] = {
            "median_us": statistics.median(blocks),
            "min_us": min(blocks),
            "max_us": max(blocks),
            "cpu_median_us": statistics.median(cpu_blocks),
        }
    med = results["ucfas"]["median_us"]
    integ, guard = results["ucfas_integral"]["median_us"], results["ucfas_guard_fallback"]["median_us"]
    obs, comp = results["ucfas_observer"]["median_us"], results["ucfas_observer_lag_delay"]["median_us"]
    print(
        f"controller step: {med:.2f} us/call median (CPU time {results['ucfas']['cpu_median_us']:.2f}; "
        f"integral {integ:.2f}, guard fallback {guard:.2f}) "
        f"over {args.repeats} x {args.calls} calls; floor {FLOOR_US:.0f} us: "
        f"{'ok' if med < FLOOR_US else 'ABOVE FLOOR'}; observer {obs:.2f} us/call (CPU time "
        f"{results['ucfas_observer']['cpu_median_us']:.2f}; floor {OBSERVER_FLOOR_US:.0f} us: "
        f"{'ok' if obs < OBSERVER_FLOOR_US else 'ABOVE FLOOR'}), observer + lag + delay {comp:.2f}"
    )
    print(
        json.dumps(
            {
                "benchmark": "controller",
                "median_us_per_call": med,
                "cpu_median_us_per_call": results["ucfas"]["cpu_median_us"],
                "floor_us": FLOOR_US,
                "meets_floor": med < FLOOR_US,
                "observer_median_us_per_call": obs,
                "observer_floor_us": OBSERVER_FLOOR_US,
                "observer_meets_floor": obs < OBSERVER_FLOOR_US,
                "calls_per_block": args.calls,
                "blocks": args.repeats,
                "python": sys.version.split()[0],
                "variants": results,
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
