"""``ucfas-mav simulate``: the paper's experiment in process (UC-FAS on a rigid body, no MAVLink).

Defaults reproduce the paper: the 3-D spiral with its yaw wave (:class:`PaperSpiral`), 100 s,
250 Hz control, ``VehicleParams.paper()``, ``UCFASGains.paper()``, Z-Y-X kinematics, the
vehicle starting at rest and level at the spiral's start point. Figures (PNG) go to
``--out`` (default ``logs/sim`` under the current directory, git-ignored), named
``<trajectory>_3d.png`` (the paper's 3-D figure), ``<trajectory>_responses.png`` (the 6-DOF
responses), ``<trajectory>_errors.png`` and ``<trajectory>_commands.png``; an existing
file of the same name is replaced.

From rest the spiral starts 0.94 m/s ahead of the vehicle: with the paper's gains the
transient reaches about 21 deg of roll and 0.19 N m of torque in the first second
(unsaturated), is gone by 5 s, and the error after 10 s is about 4e-8 m RMS, limited by
the zero-order hold of the 250 Hz command (it halves at 500 Hz). ``--start reference``
starts exactly on the reference (no transient).

Exit status: 0 on success, 1 if the flight diverged (the summary / JSON still printed),
2 for bad arguments or input files (one ``error: ...`` line on stderr).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from ucfas_mav.commands.trajectory_options import HELP as TRAJECTORY_OPTIONS_HELP
from ucfas_mav.commands.trajectory_options import parse_trajectory_options
from ucfas_mav.core import clock
from ucfas_mav.core.class_spec import class_spec
from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.jsonsafe import strict_json
from ucfas_mav.core.metrics import DEFAULT_SETTLE_S, TrackingMetrics
from ucfas_mav.core.toml_file import read_toml

DEFAULT_OUT = Path("logs") / "sim"

_DESCRIPTION = (
    "Fly a reference with the UC-FAS controller on the in-process rigid body (no MAVLink). "
    "Defaults reproduce the paper: the 3-D spiral with its yaw wave, 100 s, 250 Hz control, "
    "the paper's vehicle and gains, Z-Y-X kinematics, starting at rest at the spiral's start. "
    "Writes <trajectory>_3d.png, _responses.png, _errors.png, _commands.png to --out and "
    "prints a summary (or one JSON object). Exit status 1 if the flight diverged, 2 for bad input."
)



class _UserError(UcfasError):
    """A problem with the user's arguments or files: reported as one line, exit 2."""


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add the ``simulate`` sub-command."""
    from ucfas_mav.reference.trajectories import TRAJECTORY_NAMES

    p = subparsers.add_parser(
        "simulate",
        help="fly a reference with UC-FAS on the in-process rigid body (the paper's experiment)",
        description=_DESCRIPTION,
    )
    p.add_argument(
        "--trajectory", default="spiral", choices=TRAJECTORY_NAMES, help="reference to fly (default: spiral)"
    )
    p.add_argument(
        "--trajectory-options",
        metavar="JSON",
        default=None,
        help=TRAJECTORY_OPTIONS_HELP,
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="simulated time [s] (default: the trajectory's own, 100 s for the spiral)",
    )
    p.add_argument("--rate", type=float, default=250.0, metavar="HZ", help="control rate [Hz] (default: 250)")
    p.add_argument(
        "--substeps", type=int, default=1, metavar="N", help="RK4 plant steps per control period (default: 1)"
    )
    p.add_argument(
        "--kinematics",
        choices=("zyx", "as-printed"),
        default="zyx",
        help="Euler-rate convention of the controller's model: zyx (physical, default) or "
        "as-printed (the paper's text, for comparison)",
    )
    p.add_argument(
        "--integral",
        type=float,
        nargs="?",
        const=-2.0,
        default=None,
        metavar="POLE",
        help="add integral action to every UC-FAS loop with one extra pole [1/s] "
        "(default -2 when given without a value): removes steady error under model mismatch",
    )
    p.add_argument(
        "--config",
        type=Path,
        default=None,
        metavar="FILE.toml",
        help="vehicle parameters (VehicleParams TOML; default: the paper's)",
    )
    p.add_argument(
        "--scenario",
        type=Path,
        default=None,
        metavar="FILE.toml",
        help="disturbances: Scenario fields (top level or a [scenario] table), e.g. mass_scale, "
        "wind_ned_mps + drag_nspm, position_noise_std_m, latency_steps, motor_time_constant_s",
    )
    p.add_argument(
        "--start",
        choices=("rest", "reference"),
        default=None,
        help="initial state: at rest at the start point, or exactly on the reference "
        "(default: rest, unless the scenario file says otherwise)",
    )
    p.add_argument(
        "--seed", type=int, default=None, help="seed of the scenario's random streams (default: 0)"
    )
    p.add_argument(
        "--settle",
        type=float,
        default=DEFAULT_SETTLE_S,
        metavar="S",
        help="time excluded from the error statistics [s] (default: 10)",
    )
    p.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        metavar="DIR",
        help="directory for the figures (default: logs/sim)",
    )
    p.add_argument(
        "--record",
        nargs="?",
        const="",
        default=None,
        metavar="FILE.mcap",
        help="also record the run to MCAP (/ucfas/step per control step, as ucfas-mav fly does; "
        "log time = start + simulated time); default file logs/YYYYmmdd-HHMMSS_simulate.mcap",
    )
    p.add_argument("--no-plots", action="store_true", help="do not draw figures")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the summary")
    p.add_argument("--strict", action="store_true",
                   help="refuse to run a start the pre-flight check finds outside the region of attraction")
    p.set_defaults(func=run)


def _trajectory_options(text: str | None) -> dict[str, Any]:
    try:
        return parse_trajectory_options(text)
    except ValueError as exc:
        raise _UserError(str(exc)) from None


def _scenario(args: argparse.Namespace) -> Any:
    from ucfas_mav.simulation import Scenario

    fields: dict[str, Any] = {}
    if args.scenario is not None:
        data = read_toml(args.scenario, _UserError, "scenario file", table="scenario")
        known = set(Scenario.__dataclass_fields__)
        unknown = sorted(set(data) - known)
        if unknown:
            raise _UserError(
                f"{args.scenario}: unknown scenario field(s) {', '.join(unknown)}; "
                f"known: {', '.join(sorted(known))}"
            )
        fields.update({k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})
    fields.setdefault("start", "rest")
    if args.start is not None:
        fields["start"] = args.start
    if args.seed is not None:
        fields["seed"] = args.seed
    try:
        return Scenario(**fields)
    except (TypeError, ValueError) as exc:
        raise _UserError(f"scenario: {exc}") from None


def _finite_positive(name: str, value: float | None) -> None:
    if value is not None and (not math.isfinite(value) or value <= 0):
        raise _UserError(f"{name} must be a positive number, got {value}")


#: Largest plant (RK4) rate, control rate x substeps [Hz]: 1 us steps, far below any time
#: constant of the model; more only burns time (a typo such as --substeps 100000000 would
#: otherwise run for hours).
MAX_PHYSICS_RATE_HZ = 1e6


def _simulate(args: argparse.Namespace) -> tuple[dict[str, Any], bool]:
    from ucfas_mav.control.ucfas import IntegralAction, UCFASController
    from ucfas_mav.core.gains import UCFASGains
    from ucfas_mav.core.params import ParamsError, VehicleParams
    from ucfas_mav.reference.trajectories import make_trajectory
    from ucfas_mav.simulation import simulate

    _finite_positive("--duration", args.duration)
    _finite_positive("--rate", args.rate)
    if args.substeps < 1:
        raise _UserError(f"--substeps must be >= 1, got {args.substeps}")
    if args.rate * args.substeps > MAX_PHYSICS_RATE_HZ:
        raise _UserError(
            f"--rate {args.rate:g} Hz x --substeps {args.substeps} is a physics rate of "
            f"{args.rate * args.substeps:.3g} Hz; at most {MAX_PHYSICS_RATE_HZ:.0e} Hz"
        )
    if not math.isfinite(args.settle) or args.settle < 0:
        raise _UserError(f"--settle must be >= 0, got {args.settle}")
    if args.duration is not None and args.duration * args.rate < 1:
        raise _UserError(f"--duration {args.duration} s is shorter than one control period at {args.rate} Hz")
    try:
        params = VehicleParams.load_toml(args.config) if args.config else VehicleParams.paper()
    except ParamsError as exc:
        raise _UserError(str(exc)) from None
    except OSError as exc:
        raise _UserError(f"cannot read {args.config}: {exc.strerror or exc}") from None
    opts = _trajectory_options(args.trajectory_options)
    if args.duration is not None and args.trajectory != "minsnap" and "duration_s" not in opts:
        opts["duration_s"] = args.duration
    try:
        trajectory = make_trajectory(args.trajectory, **opts)
    except ValueError as exc:
        raise _UserError(f"trajectory: {exc}") from None
    scenario = _scenario(args)
    if not args.no_plots:  # fail before a long run, not after it
        try:
            args.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise _UserError(f"cannot create output directory {args.out}: {exc.strerror or exc}") from None
    integral = None
    if args.integral is not None:
        try:
            integral = IntegralAction.augment(UCFASGains.paper(), pole=args.integral)
        except ValueError as exc:
            raise _UserError(f"--integral: {exc}") from None
    controller = UCFASController(params, UCFASGains.paper(), kinematics=args.kinematics, integral=integral)
    from ucfas_mav.feasibility.preflight import applicable, check_before_start, simulation_start_error

    e0 = simulation_start_error(controller, trajectory, params, scenario) if applicable(controller) else None
    line, refusal = check_before_start(controller, params, trajectory, strict=args.strict, start_error=e0)
    if refusal is not None:
        raise _UserError(refusal)
    recorder = _open_recorder(args, trajectory, scenario, params, controller)
    if line.startswith("pre-flight warning"):  # inside R: nothing to say; after the set-up's own errors
        print(line, file=sys.stderr)
    wall0 = time.perf_counter()
    try:
        result = simulate(
            controller,
            trajectory,
            params,
            duration_s=args.duration,
            rate_hz=args.rate,
            physics_substeps=args.substeps,
            scenario=scenario,
            on_step=None if recorder is None else _step_recorder(recorder),
        )
    except ValueError as exc:  # e.g. a reference that needs free fall at its start
        raise _UserError(str(exc)) from None
    finally:
        record_summary = recorder.close() if recorder is not None else None
    wall = time.perf_counter() - wall0
    figures: dict[str, str] = {}
    if result.steps == 0:
        metrics = None
    else:
        metrics = result.metrics(settle_s=args.settle)
        if not args.no_plots:
            figures = _figures(result, args.out, args.trajectory, args.settle)
    summary: dict[str, Any] = {
        "trajectory": args.trajectory,
        "kinematics": args.kinematics,
        "rate_hz": result.rate_hz,
        "physics_substeps": result.physics_substeps,
        "steps": result.steps,
        "wall_time_s": wall,
        "steps_per_s": result.steps / wall if wall > 0 else None,
        # the shared metric definition (ucfas_mav.core.metrics), same keys as fly / analyze
        **(metrics.to_dict() if metrics else dict.fromkeys(TrackingMetrics.__dataclass_fields__)),
        "settle_s": metrics.settle_s if metrics else args.settle,
        "duration_s": result.steps / result.rate_hz,
        "divergence": result.divergence,
        "divergence_reason": result.divergence_reason,
        "divergence_time_s": result.divergence_time_s,
        "figures": figures,
        "record": str(recorder.path) if recorder is not None else None,
        "record_dropped": record_summary.dropped if record_summary is not None else None,
        "trajectory_spec": trajectory.describe(),
        "scenario": scenario.to_dict(),
        "vehicle": params.to_dict(),
        "controller": controller.to_config(),
    }
    return summary, result.divergence


def _open_recorder(
    args: argparse.Namespace, trajectory: Any, scenario: Any, params: Any, controller: Any
) -> Any:
    """The Recorder for ``--record`` (None without it)."""
    if args.record is None:
        return None
    from ucfas_mav.log.format import RunMetadata
    from ucfas_mav.log.recorder import Recorder, RecorderError, new_log_recorder

    meta = RunMetadata(
        vehicle="simulate",
        side="bridge",
        connection="in-process",
        autopilot="none (in-process rigid body)",
        output_mode="thrust-torque",
        rate_hz=args.rate,
        trajectory={"name": args.trajectory, **trajectory.describe()},
        seed=scenario.seed,
        controller_class=class_spec(type(controller)),
        controller_config=controller.to_config(),
        vehicle_params=params.to_dict(),
        extra={
            "scenario": json.dumps(strict_json(scenario.to_dict())),
            "physics_substeps": str(args.substeps),
        },
    )
    try:
        if args.record:
            return Recorder(Path(args.record), meta)
        return new_log_recorder("logs", "simulate", meta)
    except (RecorderError, OSError) as exc:
        raise _UserError(f"cannot record to {args.record or 'logs/'}: {exc}") from None


def _step_recorder(recorder: Any) -> Any:
    """An ``on_step`` tap turning each control step into a StepRecord.

    Log clock = wall time at the start + simulated time; the setpoint is "sent" at the
    state's instant (no latency in process); ``compute_s`` is the measured wall time.
    """
    from ucfas_mav.core.types import FlightPhase, StepRecord

    t0_ns = clock.host_time_ns()

    def tap(k: int, state: Any, reference: Any, output: Any, compute_s: float) -> None:
        received = t0_ns + round(state.time_s * 1e9)
        recorder.step(
            StepRecord(
                step=k,
                phase=FlightPhase.TRACK,
                state=state,
                reference=reference,
                output=output,
                state_received_ns=received,
                setpoint_sent_ns=received,  # the plant applies it at the same simulated instant
                compute_s=compute_s,
                state_age_s=0.0,
            )
        )

    return tap


def _figures(result: Any, out: Path, name: str, settle_s: float) -> dict[str, str]:
    import numpy as np

    from ucfas_mav.analysis import plots
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _UserError(f"cannot create output directory {out}: {exc.strerror or exc}") from None
    yaw_err = result.euler_rad[:, 2] - result.reference_yaw_rad
    params = result.params
    try:
        paths = {
            "trajectory_3d": plots.plot_trajectory_3d(
                result.position_ned_m,
                result.reference_position_ned_m,
                out / f"{name}_3d.png",
                title=f"Tracking control follows a 3-D {name} trajectory ({result.controller_name})",
            ),
            "responses": plots.plot_tracking_responses(
                result.time_s,
                result.position_ned_m,
                result.reference_position_ned_m,
                result.euler_rad,
                result.reference_euler_rad(),
                out / f"{name}_responses.png",
                title="Tracking responses for 6-DOF (reference roll/pitch from differential flatness)",
            ),
            "errors": plots.plot_tracking_errors(
                result.time_s,
                result.position_error_ned_m,
                yaw_err,
                out / f"{name}_errors.png",
                settle_s=settle_s,
            ),
            "commands": plots.plot_commands(
                result.time_s,
                result.thrust_n,
                result.torque_frd_nm,
                out / f"{name}_commands.png",
                thrust_limits_n=(params.thrust_min_n, params.thrust_max_n),
                torque_limits_nm=params.torque_max_nm,
                title=f"Commands (limits: thrust [{params.thrust_min_n:g}, {params.thrust_max_n:g}] N, "
                f"|torque| <= {', '.join(f'{v:g}' for v in params.torque_max_nm)} N m; "
                f"saturated {float(np.sum(result.saturated)) / result.rate_hz:.3f} s)",
            ),
        }
    except OSError as exc:
        raise _UserError(f"cannot write figures to {out}: {exc.strerror or exc}") from None
    return {k: str(v) for k, v in paths.items()}


def _fmt(value: float | None, unit: str) -> str:
    return "n/a" if value is None else f"{value:.3e} {unit}"


def _print_summary(s: dict[str, Any]) -> None:
    print(
        f"ucfas-mav simulate: {s['trajectory']}, {s['duration_s']:.3f} s at {s['rate_hz']:g} Hz "
        f"({s['steps']} steps, {s['wall_time_s']:.2f} s wall, {s['steps_per_s'] or 0:.0f} steps/s)"
    )
    print(
        f"  controller UC-FAS, kinematics {s['kinematics']}, vehicle {s['vehicle']['mass_kg']} kg, "
        f"start {s['scenario']['start']}"
    )
    print(
        f"  position error after {s['settle_s']:g} s: rms {_fmt(s['position_rms_m'], 'm')}, "
        f"max {_fmt(s['position_max_m'], 'm')}"
    )
    print(f"  yaw error: rms {_fmt(s['yaw_rms_rad'], 'rad')}, max {_fmt(s['yaw_max_rad'], 'rad')}")
    sat = s["saturated_s"]
    print(f"  saturated: {'n/a' if sat is None else f'{sat:.3f} s'}")
    if s["divergence"]:
        print(f"  DIVERGED at t = {s['divergence_time_s']:.3f} s: {s['divergence_reason']}")
    for name, path in s["figures"].items():
        print(f"  figure {name}: {path}")


def run(args: argparse.Namespace) -> int:
    """Run the simulation, draw the figures, print the summary; returns the exit status."""
    try:
        summary, diverged = _simulate(args)
    except _UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(strict_json(summary), allow_nan=False))
    else:
        _print_summary(summary)
    if diverged:
        print(
            f"error: the flight diverged at t = {summary['divergence_time_s']:.3f} s: "
            f"{summary['divergence_reason']}",
            file=sys.stderr,
        )
        return 1
    return 0
