"""Disturbance observer and actuator compensation: the tracking figures.

* Stress (the bench's stress scenario: ``--mass-scale 1.1 --inertia-scale 1.2 --motor-lag 0.03
  --latency-steps 2 --noise 1 --wind 2,0,0 --gust 0.5``), every reference, RMS after 10 s of a
  30 s run (true state), for ``ucfas-integral``, ``ucfas-dob``, ``ucfas-dob-comp`` (observer
  told the 30 ms lag and 8 ms delay). Floor: 3 mm for every reference with the observer.
* Nominal accuracy: ``ucfas-dob`` on the paper's 100 s spiral, in process (floor 5e-8 m) and
  over MAVLink on the bundled default-profile vehicle in lockstep (floor 2e-7 m).
* The cases that diverge without compensation: 80 ms latency (20 steps) and a 100 ms motor
  lag, spiral, 30 s: ``ucfas`` against ``ucfas-comp`` and ``ucfas-dob-comp``, in process and
  over MAVLink (the bundled vehicle's rotor lag; 80 ms on its link's uplink, vehicle time).

Compute time per call is ``bench_controller.py``'s (observer variant, floor 25 us).
Prints a human table and one JSON object on a line of its own. The runs are deterministic.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

from ucfas_mav.bench import BenchCase, noise_scenario_fields, run_bench
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.simulation import Scenario

REFERENCES = ("spiral", "circle", "figure8", "minsnap", "large-error")
STRESS = Scenario(mass_scale=1.1, inertia_scale=1.2, motor_time_constant_s=0.03, latency_steps=2,
                  wind_ned_mps=(2.0, 0.0, 0.0), gust_std_mps=0.5, drag_nspm=0.1, **noise_scenario_fields(1.0))
STRESS_FLOOR_M = 3e-3
NOMINAL_FLOOR_M = 5e-8
NOMINAL_MAVLINK_FLOOR_M = 2e-7


def _rms(result) -> float | None:
    return None if result.metrics is None or result.status != "ok" else result.metrics.position_rms_m


def _row(result) -> dict:
    m = result.metrics
    return {"status": result.status, "rms_m": _rms(result), "divergence_time_s": result.divergence_time_s,
            "true_rms_m": None if m is None or result.status != "ok" else m.true_position_rms_m,
            "message": result.divergence_reason}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--no-mavlink", action="store_true", help="skip the MAVLink flights")
    args = ap.parse_args(argv)
    params = VehicleParams.paper()
    t0 = time.perf_counter()
    stress_ctls = ("ucfas-integral", "ucfas-dob", "ucfas-dob-comp")
    cases = [BenchCase(c, r, params, STRESS) for c in stress_ctls for r in REFERENCES]
    cases.append(BenchCase("ucfas-dob", "spiral", params, Scenario(), duration_s=100.0))
    diverging = {"latency_80ms": Scenario(latency_steps=20),
                 "motor_lag_100ms": Scenario(motor_time_constant_s=0.1)}
    div_ctls = ("ucfas", "ucfas-comp", "ucfas-dob-comp")
    cases += [BenchCase(c, "spiral", params, sc) for sc in diverging.values() for c in div_ctls]
    if not args.no_mavlink:
        cases.append(BenchCase("ucfas-dob", "spiral", params, Scenario(), duration_s=100.0,
                               transport="mavlink"))
        cases += [BenchCase(c, "spiral", params, sc, transport="mavlink")
                  for sc in diverging.values() for c in div_ctls]
    results = run_bench(cases, jobs=args.jobs)
    it = iter(results)
    stress = {c: {r: _rms(next(it)) for r in REFERENCES} for c in stress_ctls}
    nominal = _rms(next(it))

    def diverging_rows() -> dict[str, dict[str, dict]]:
        return {name: {c: _row(next(it)) for c in div_ctls} for name in diverging}

    div = diverging_rows()
    nominal_mav = None if args.no_mavlink else _rms(next(it))
    div_mav = None if args.no_mavlink else diverging_rows()
    worst_dob = max((v for v in stress["ucfas-dob-comp"].values() if v is not None), default=None)
    ok_stress = worst_dob is not None and all(v is not None for v in stress["ucfas-dob-comp"].values()) \
        and worst_dob < STRESS_FLOOR_M
    print("stress RMS after 10 s [m]:")
    print("  " + " ".join(f"{r:>12}" for r in ("controller", *REFERENCES)))
    for c in stress_ctls:
        cells = (f"{(v if v is not None else float('nan')):12.3g}" for v in stress[c].values())
        print("  " + f"{c:>12} " + " ".join(cells))
    mav = "-" if nominal_mav is None else f"{nominal_mav:.3g}"
    print(f"nominal ucfas-dob spiral 100 s: in process {nominal:.3g} m (floor {NOMINAL_FLOOR_M:g}), "
          f"MAVLink {mav} m (floor {NOMINAL_MAVLINK_FLOOR_M:g})")
    for where, rows in (("in process", div), ("MAVLink", div_mav or {})):
        for name, row in rows.items():
            cells = (f"{c} {v['status']} rms {v['rms_m']}" for c, v in row.items())
            print(f"{name} ({where}): " + ", ".join(cells))
    print(json.dumps({
        "benchmark": "observer",
        "stress_rms_m": stress,
        "stress_floor_m": STRESS_FLOOR_M,
        "stress_worst_observer_compensated_m": worst_dob,
        "stress_meets_floor": ok_stress,
        "nominal_in_process_rms_m": nominal,
        "nominal_in_process_meets_floor": nominal is not None and nominal < NOMINAL_FLOOR_M,
        "nominal_mavlink_rms_m": nominal_mav,
        "nominal_mavlink_meets_floor": nominal_mav is not None and nominal_mav < NOMINAL_MAVLINK_FLOOR_M,
        "diverging_cases": div,
        "diverging_cases_mavlink": div_mav,
        "wall_s": time.perf_counter() - t0,
        "python": sys.version.split()[0],
    }))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
