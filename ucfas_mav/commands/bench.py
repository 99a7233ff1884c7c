"""``ucfas-mav bench``: every controller on every reference, in parallel, in process or over MAVLink.

Prints an aligned table (``--json``: one JSON document instead); ``--out DIR`` also
writes ``bench.txt``, ``bench.json`` and ``bench_rms.png`` (bar chart of RMS error per
reference and controller). Scenario knobs change the simulated vehicle, not the
controllers' model of it. Exit code 0 when every run finished (diverged runs are
results, not failures), 1 when a run could not be carried out, 2 for bad arguments.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ucfas_mav.core.metrics import DEFAULT_SETTLE_S


def _number(text: str, *, strictly_positive: bool) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    ok = v > 0.0 if strictly_positive else v >= 0.0
    if not (math.isfinite(v) and ok):
        raise argparse.ArgumentTypeError(
            f"must be a finite number {'>' if strictly_positive else '>='} 0, got {text!r}"
        )
    return v


def _positive(text: str) -> float:
    return _number(text, strictly_positive=True)


def _nonnegative(text: str) -> float:
    return _number(text, strictly_positive=False)


def _count(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return v


def _jobs(text: str) -> int:
    v = _count(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return v


def _vec3(text: str) -> tuple[float, float, float]:
    parts = [p for p in text.replace(" ", "").split(",") if p]
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected N,E,D numbers, got {text!r}") from None
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected three finite numbers N,E,D, got {text!r}")
    return values  # type: ignore[return-value]


def _names(values: list[str] | None) -> list[str] | None:
    if values is None:
        return None
    out: list[str] = []
    for v in values:
        out.extend(p for p in v.split(",") if p)
    return out


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bench`` sub-command."""
    from ucfas_mav.bench import CONTROLLER_NAMES, DEFAULT_DURATION_S, NOISE_LEVEL_1, REFERENCE_NAMES

    p = subparsers.add_parser(
        "bench",
        help="compare UC-FAS with the baselines on every reference (in process or over MAVLink)",
        description=(
            "Run every controller on every reference in the in-process simulation (or, with --mavlink, "
            "against the bundled vehicle over UDP), in parallel, "
            "and report per run: RMS and max position error after --settle seconds, the peak error "
            "including the transient, yaw error, time at an actuator limit, RMS thrust and torque, "
            "divergence. Scenario options change the simulated vehicle, not the controllers' model."
        ),
    )
    p.add_argument(
        "--controllers",
        nargs="+",
        metavar="NAME",
        help=f"controllers (space or comma separated; default all: {', '.join(CONTROLLER_NAMES)})",
    )
    p.add_argument(
        "--references",
        nargs="+",
        metavar="NAME",
        help=f"references (default all: {', '.join(REFERENCE_NAMES)})",
    )
    p.add_argument(
        "--duration",
        type=_positive,
        default=DEFAULT_DURATION_S,
        metavar="S",
        help=f"simulated seconds per run (default {DEFAULT_DURATION_S:g})",
    )
    p.add_argument("--rate", type=_positive, default=250.0, metavar="HZ", help="control rate (default 250)")
    p.add_argument(
        "--settle",
        type=_nonnegative,
        default=DEFAULT_SETTLE_S,
        metavar="S",
        help=f"seconds excluded from the error statistics (default {DEFAULT_SETTLE_S:g})",
    )
    p.add_argument(
        "--params",
        type=Path,
        metavar="TOML",
        help="vehicle parameters (default: the paper's set-up, VehicleParams.paper())",
    )
    p.add_argument(
        "--mass-scale",
        type=_positive,
        default=1.0,
        metavar="X",
        help="simulated mass = X times the controllers' (default 1)",
    )
    p.add_argument(
        "--inertia-scale",
        type=_positive,
        default=1.0,
        metavar="X",
        help="simulated inertia = X times the controllers' (default 1)",
    )
    p.add_argument(
        "--thrust-scale",
        type=_positive,
        default=1.0,
        metavar="X",
        help="produced thrust = X times the command (default 1)",
    )
    p.add_argument(
        "--wind",
        type=_vec3,
        default=(0.0, 0.0, 0.0),
        metavar="N,E,D",
        help="constant wind [m/s, NED] (acts through drag)",
    )
    p.add_argument(
        "--gust",
        type=_nonnegative,
        default=0.0,
        metavar="STD",
        help="gust standard deviation per axis [m/s] (Gauss-Markov, 2 s correlation)",
    )
    p.add_argument(
        "--drag",
        type=_nonnegative,
        default=None,
        metavar="C",
        help="linear drag [N s/m] (default 0, or 0.1 when --wind/--gust is given)",
    )
    p.add_argument(
        "--noise",
        type=_nonnegative,
        default=0.0,
        metavar="LEVEL",
        help="sensor noise level: LEVEL x ({:g} m, {:g} m/s, {:g} rad, {:g} rad/s) std on position, "
        "velocity, Euler angles, rates (default 0)".format(*NOISE_LEVEL_1),
    )
    p.add_argument(
        "--latency-steps",
        type=_count,
        default=0,
        metavar="N",
        help="command delay in control periods (default 0)",
    )
    p.add_argument(
        "--motor-lag",
        type=_nonnegative,
        default=0.0,
        metavar="S",
        help="first-order motor time constant [s] (default 0)",
    )
    p.add_argument("--seed", type=_count, default=0, help="seed of noise and gusts (default 0)")
    p.add_argument(
        "--jobs",
        type=_jobs,
        default=None,
        metavar="N",
        help="parallel worker processes (default: the machine's cores)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON document instead of the table")
    p.add_argument(
        "--out", type=Path, metavar="DIR", help="also write bench.txt, bench.json and bench_rms.png to DIR"
    )
    p.add_argument(
        "--mavlink",
        action="store_true",
        help="fly each run against the bundled vehicle (sim_vehicle subprocess, lockstep, thrust-torque "
        "setpoints through the bridge) instead of in process; large-error is not available there, "
        "--latency-steps delays the setpoints on the vehicle's link (vehicle time)",
    )
    p.add_argument(
        "--output-mode",
        choices=("thrust-torque", "rates-thrust"),
        default="thrust-torque",
        help="with --mavlink: the setpoint path (rates-thrust: body rates through the vehicle's PX4 "
        "rate loop with PX4's default gains, converted by the bridge for that loop)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=run)


def _scenario(args: argparse.Namespace):  # -> Scenario
    from ucfas_mav.bench import DEFAULT_WIND_DRAG_NSPM, noise_scenario_fields
    from ucfas_mav.simulation import Scenario

    windy = any(args.wind) or args.gust > 0.0
    drag = args.drag if args.drag is not None else (DEFAULT_WIND_DRAG_NSPM if windy else 0.0)
    return Scenario(
        mass_scale=args.mass_scale,
        inertia_scale=args.inertia_scale,
        thrust_scale=args.thrust_scale,
        wind_ned_mps=args.wind,
        gust_std_mps=args.gust,
        drag_nspm=drag,
        latency_steps=args.latency_steps,
        motor_time_constant_s=args.motor_lag,
        seed=args.seed,
        **noise_scenario_fields(args.noise),
    )


def run(args: argparse.Namespace) -> int:
    """Run the benchmark; returns the exit code."""
    from ucfas_mav.bench import (
        CONTROLLER_NAMES,
        MAVLINK_UNSUPPORTED_REFERENCES,
        REFERENCE_NAMES,
        BenchError,
        build_cases,
        format_table,
        plot_rms,
        results_to_json,
        run_bench,
    )
    from ucfas_mav.core.params import ParamsError, VehicleParams

    try:
        params = VehicleParams.load_toml(args.params) if args.params else VehicleParams.paper()
        scenario = _scenario(args)
        references = _names(args.references)
        if references is None:
            references = list(REFERENCE_NAMES)
            if args.mavlink:
                references = [r for r in references if r not in MAVLINK_UNSUPPORTED_REFERENCES]
                if not args.quiet:
                    print(
                        f"note: {', '.join(MAVLINK_UNSUPPORTED_REFERENCES)} is not flown over MAVLink "
                        "(the flight takes off to the reference start)",
                        file=sys.stderr,
                    )
        cases = build_cases(
            _names(args.controllers) or list(CONTROLLER_NAMES),
            references,
            params,
            scenario,
            duration_s=args.duration,
            rate_hz=args.rate,
            settle_s=args.settle,
            transport="mavlink" if args.mavlink else "in-process",
            output_mode=args.output_mode,
        )
    except (BenchError, ParamsError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2

    def progress(result, done: int, total: int) -> None:
        if not args.quiet:
            c = result.case
            print(
                f"bench [{done}/{total}] {c.controller} on {c.reference}: {result.status} "
                f"({result.wall_s:.1f} s)",
                file=sys.stderr,
            )

    results = run_bench(cases, jobs=args.jobs, progress=progress)
    table = format_table(results)
    doc = results_to_json(results)
    if args.out is not None:
        try:
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / "bench.txt").write_text(table + "\n")
            (args.out / "bench.json").write_text(doc + "\n")
            plot_rms(results, args.out / "bench_rms.png")
        except OSError as exc:
            print(f"error: cannot write to {args.out}: {exc}", file=sys.stderr)
            return 1
    print(doc if args.json else table)
    failed = [r for r in results if r.error is not None]
    for r in failed:
        print(f"error: {r.case.controller} on {r.case.reference}: {r.error}", file=sys.stderr)
    return 1 if failed else 0
