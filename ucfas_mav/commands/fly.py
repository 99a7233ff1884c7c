"""``ucfas-mav fly``: fly a reference with the UC-FAS controller (or another, ``--controller``) over MAVLink.

With no arguments: starts the bundled vehicle (``python -m sim_vehicle``) as a
subprocess in lockstep on free local UDP ports, flies the paper's spiral (100 s at
250 Hz, thrust-torque setpoints), records every frame and step into ``logs/``, prints a
summary and exits 0. ``--connect URL`` flies an external PX4 or ArduPilot endpoint in
real time instead (``--config`` gives its mass and inertia).

Exit codes: 0 flight complete; 1 connection or handshake failure (refusals included);
2 bad arguments; 3 flight aborted (stale state, vehicle lost, mode taken away, envelope left, or a plan
flown to its end without tracking);
130 interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import math
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from ucfas_mav.commands.trajectory_options import HELP as TRAJECTORY_OPTIONS_HELP
from ucfas_mav.commands.trajectory_options import parse_trajectory_options
from ucfas_mav.control.factory import CONTROLLER_CHOICES, ControllerChoiceError, make_controller
from ucfas_mav.core.class_spec import class_spec
from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.logs import AttachedHandler, GuardedHandler
from ucfas_mav.core.metrics import DEFAULT_SETTLE_S
from ucfas_mav.core.params import ParamsError, VehicleParams
from ucfas_mav.flight.bridge import EXIT_HANDSHAKE, EXIT_INTERRUPTED, BridgeConfig, FlightResult
from ucfas_mav.flight.session import FlightSession, Session, SessionUsageError, open_session, px4_version
from ucfas_mav.flight.supervision import FlightEnvelope
from ucfas_mav.log import live as live_view
from ucfas_mav.log.format import RunMetadata
from ucfas_mav.log.recorder import Recorder, RecorderError, RecorderSummary, new_log_recorder
from ucfas_mav.mavlink.autopilot import HandshakeError, VehicleIdentity
from ucfas_mav.mavlink.link import LinkError, MavLink
from ucfas_mav.mavlink.setpoints import OutputMode
from ucfas_mav.mavlink.signing import SigningKeyError, load_signing_key
from ucfas_mav.reference.plan import PlanOptions
from ucfas_mav.reference.trajectories import TRAJECTORY_NAMES, Trajectory, make_trajectory

_LOG = logging.getLogger(__name__)

EXIT_USAGE = 2
#: The bundled vehicle's lossy-link options ``fly`` passes through (name, metavar, help).
_LINK_OPTIONS = (
    ("link-latency-ms", "MS", "one-way delay [ms]"),
    ("link-jitter-ms", "MS", "delay spread, uniform in latency +- jitter [ms] (in order)"),
    ("link-loss", "P", "probability a datagram is lost [0, 1]"),
    ("link-duplicate", "P", "probability a datagram arrives twice [0, 1]"),
    ("link-reorder", "P", "probability a datagram arrives after the next one [0, 1]"),
    ("link-seed", "N", "seed of the link's draws (default 0)"),
)


def _link_args(args: argparse.Namespace) -> tuple[str, ...]:
    """The lossy-link options given to ``fly``, as ``sim_vehicle`` arguments."""
    out: list[str] = []
    for name, _, _ in _LINK_OPTIONS:
        v = getattr(args, name.replace("-", "_"), None)
        if v is not None:
            out += [f"--{name}", str(v)]
    return tuple(out)


class UsageError(UcfasError, ValueError):
    """Bad command-line arguments or configuration (exit code 2)."""


def register(subparsers: Any) -> None:
    """Add the ``fly`` sub-command."""
    p = subparsers.add_parser(
        "fly",
        help="fly a reference over MAVLink (default: the bundled vehicle, the paper's spiral)",
        description="Fly a reference with the UC-FAS controller over MAVLink. Without --connect the "
        "bundled vehicle is started in lockstep and the paper's spiral is flown and recorded.",
        epilog="Ctrl-C (or SIGTERM) stops cleanly: with the bundled vehicle the bridge commands LAND and "
        "waits "
        "for it to land and disarm (Ctrl-C again to stop waiting); with PX4 / ArduPilot it stops streaming "
        "and leaves the vehicle to its offboard-loss failsafe (PX4: COM_OBL_RC_ACT after COM_OF_LOSS_T; "
        "ArduPilot: level and hold after GUID_TIMEOUT). The log is finished either way. Exit codes: 0 flight "
        "complete, 1 connection or handshake refused, 2 bad arguments, 3 flight aborted (stale state, "
        "vehicle lost, mode taken away), 130 interrupted.",
    )
    p.add_argument(
        "--connect",
        metavar="URL",
        help="external vehicle, any pymavlink connection string (udpin:0.0.0.0:14540 PX4 SITL; "
        "tcp:127.0.0.1:5760 or udpin:0.0.0.0:14550 ArduPilot); flown in real time",
    )
    p.add_argument(
        "--autopilot",
        choices=("px4", "ardupilot"),
        help="expected autopilot of --connect (checked against its heartbeat)",
    )
    p.add_argument(
        "--trajectory", default="spiral", choices=TRAJECTORY_NAMES, help="reference (default spiral)"
    )
    p.add_argument("--trajectory-options", metavar="JSON", default=None, help=TRAJECTORY_OPTIONS_HELP)
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="reference duration [s] (default: the trajectory's, 100 s for the spiral)",
    )
    p.add_argument("--rate", type=float, default=250.0, metavar="HZ", help="control rate [Hz] (default 250)")
    p.add_argument(
        "--output-mode",
        choices=[m.value for m in OutputMode],
        default=None,
        help="setpoint type (default thrust-torque for the bundled vehicle, rates-thrust otherwise)",
    )
    p.add_argument(
        "--setpoint-delay-ms",
        type=float,
        default=None,
        metavar="MS",
        help="rates-thrust: time from a state's measurement to its setpoint reaching the autopilot (the "
        "link both ways), spanned by the model of its rate loop (default: the bundled vehicle's "
        "--link-latency-ms round trip, else 0)",
    )
    p.add_argument(
        "--profile",
        default=None,
        metavar="NAME",
        help="bundled vehicle profile (default: the paper's ideal vehicle; 'realistic': motor lag, drag, "
        "wind, sensor noise)",
    )
    p.add_argument(
        "--realtime", action="store_true", help="run the bundled vehicle in real time, not lockstep"
    )
    p.add_argument(
        "--config",
        metavar="FILE.toml",
        help="vehicle parameters for the controller (mass, gravity, inertia, limits); "
        "required with --connect",
    )
    p.add_argument(
        "--controller",
        default="ucfas",
        choices=CONTROLLER_CHOICES,
        help="controller (default ucfas: the paper's law; ucfas-integral adds integral action; ucfas-dob a "
        "disturbance observer; geometric and cascade are the baselines). A known motor lag and command "
        "delay in --config (motor_time_constant_s, command_latency_s) are compensated by the UC-FAS variants",
    )
    gains = p.add_mutually_exclusive_group()
    gains.add_argument(
        "--gains",
        metavar="FILE.toml",
        help="the controller's gains (UC-FAS: rows z, yaw, x, y, optional [integral] or [observer] table; "
        "see ucfas_mav.control.factory)",
    )
    gains.add_argument(
        "--poles",
        metavar="SPEC",
        help="closed-loop poles [1/s], e.g. 'z=-4,-5 yaw=-4,-5 x=-5,-6,-7,-8' (keys per controller: "
        "ucfas_mav.control.factory); keys not given keep their defaults",
    )
    p.add_argument("--logs", default="logs", metavar="DIR", help="log directory (default logs/)")
    p.add_argument("--no-record", action="store_true", help="do not write a log")
    p.add_argument(
        "--live",
        metavar="[HOST:]PORT",
        help="also serve what is recorded over the Foxglove WebSocket protocol as it happens (open "
        "ws://HOST:PORT in Foxglove; HOST defaults to 127.0.0.1, 0.0.0.0 serves the network; needs "
        "pip install 'ucfas-mav[live]')",
    )
    p.add_argument(
        "--signing-key", metavar="FILE", help="MAVLink 2 signing key (32 raw bytes or 64 hex chars)"
    )
    p.add_argument(
        "--settle",
        type=float,
        default=DEFAULT_SETTLE_S,
        metavar="S",
        help=f"settling time excluded from the tracking metrics [s] (default {DEFAULT_SETTLE_S:g})",
    )
    p.add_argument("--guided-nogps", action="store_true", help="ArduPilot: GUIDED_NOGPS instead of GUIDED")
    p.add_argument(
        "--heartbeat-timeout",
        type=float,
        default=10.0,
        metavar="S",
        help="wait this long for the vehicle's heartbeat [s] (default 10)",
    )
    p.add_argument(
        "--stale",
        type=float,
        default=None,
        metavar="S",
        help="state age that starts the hold-level fallback [s] (default 0.1 real time, 2.5 lockstep)",
    )
    env = p.add_argument_group(
        "flight envelope",
        "Beyond any of these (for 0.3 s) the flight ends with exit code 3: the bundled vehicle gets "
        "hold-level setpoints then LAND; PX4 / ArduPilot are left to their offboard-loss failsafe.",
    )
    env.add_argument(
        "--max-tilt",
        type=float,
        default=60.0,
        metavar="DEG",
        help="largest tilt from the vertical [deg] (default 60, PX4's FD_FAIL_R / FD_FAIL_P)",
    )
    env.add_argument(
        "--max-altitude",
        type=float,
        default=120.0,
        metavar="M",
        help="largest height above the takeoff point [m] (default 120)",
    )
    env.add_argument(
        "--max-error",
        type=float,
        default=3.0,
        metavar="M",
        help="largest position tracking error [m] (default 3)",
    )
    lossy = p.add_argument_group(
        "lossy link (bundled vehicle)",
        "Passed to the bundled vehicle's seeded link model: VALUE for both directions or DOWN,UP "
        "(DOWN: vehicle->bridge telemetry, UP: bridge->vehicle setpoints). Delays run on vehicle "
        "time in lockstep (reproducible), on the wall clock with --realtime.",
    )
    for name, metavar, text in _LINK_OPTIONS:
        lossy.add_argument(f"--{name}", metavar=metavar, help=text)
    p.add_argument("--json", action="store_true", help="print one JSON object with the results")
    p.add_argument("--strict", action="store_true",
                   help="refuse to fly a plan the pre-flight check finds outside the region of attraction")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress messages")
    p.set_defaults(func=run)


# --- console --------------------------------------------------------------------------


class _ConsoleHandler(GuardedHandler):
    """The package's log records on stderr: progress (INFO) indented, unless ``--quiet`` or
    ``--json``; warnings as ``warning: ...`` unless ``--quiet``; errors not at all (the final
    error line is printed once by run()). The recorder takes them all in through its own
    handler (:meth:`FlightSession.record`)."""

    def __init__(self, quiet: bool, progress: bool) -> None:
        super().__init__(logging.INFO)
        self.quiet = quiet
        self.progress = progress and not quiet

    def write(self, record: logging.LogRecord) -> None:
        _clear_progress()
        level = record.levelno
        if level >= logging.ERROR:
            return
        if level >= logging.WARNING:
            if not self.quiet:
                print(f"warning: {record.getMessage()}", file=sys.stderr, flush=True)
        elif self.progress:
            print(f"  {record.getMessage()}", file=sys.stderr, flush=True)


# --- run --------------------------------------------------------------------------------


_MAX_DURATION_S = 86400.0


def _live_address(args: argparse.Namespace) -> live_view.LiveAddress | None:
    """``--live``, parsed and checked (foxglove-sdk installed, address free) before connecting."""
    if not args.live:
        return None
    if args.no_record:
        raise UsageError("--live serves what the recorder writes: it cannot go with --no-record")
    try:
        address = live_view.parse_live_address(args.live)
        live_view.check_live_available(address)
    except live_view.LiveViewError as exc:
        raise UsageError(str(exc)) from None
    return address


def _check_args(args: argparse.Namespace) -> None:
    if not (math.isfinite(args.rate) and 1.0 <= args.rate <= 1000.0):
        raise UsageError(f"--rate must be between 1 and 1000 Hz, got {args.rate:g}")
    if args.duration is not None and not (
        math.isfinite(args.duration) and 0 < args.duration <= _MAX_DURATION_S
    ):
        raise UsageError(f"--duration must be in (0, {_MAX_DURATION_S:g}] s (one day), got {args.duration:g}")
    hb = args.heartbeat_timeout
    if not (math.isfinite(hb) and 0 < hb <= 3600):
        raise UsageError(f"--heartbeat-timeout must be in (0, 3600] s, got {hb:g}")
    for name, value, top in (
        ("--max-tilt", args.max_tilt, 180.0),
        ("--max-altitude", args.max_altitude, 1e5),
        ("--max-error", args.max_error, 1e5),
    ):
        if not (math.isfinite(value) and 0 < value <= top):
            raise UsageError(f"{name} must be in (0, {top:g}], got {value:g}")
    if not (math.isfinite(args.settle) and args.settle >= 0):
        raise UsageError(f"--settle must be >= 0 s, got {args.settle:g}")
    if args.stale is not None and not (math.isfinite(args.stale) and args.stale > 0):
        raise UsageError(f"--stale must be > 0 s, got {args.stale:g}")
    if args.autopilot and not args.connect:
        raise UsageError("--autopilot goes with --connect URL (the bundled vehicle is detected)")
    if args.profile and args.connect:
        raise UsageError("--profile selects the bundled vehicle's profile; it cannot go with --connect")
    if args.realtime and args.connect:
        raise UsageError("--realtime is for the bundled vehicle; --connect endpoints always run in real time")
    if args.setpoint_delay_ms is not None and not (
        math.isfinite(args.setpoint_delay_ms) and 0.0 <= args.setpoint_delay_ms <= 1000.0
    ):
        raise UsageError(f"--setpoint-delay-ms must be in [0, 1000], got {args.setpoint_delay_ms:g}")
    if args.connect and _link_args(args):
        raise UsageError("--link-* options model the bundled vehicle's link; they cannot go with --connect")
    if _link_args(args):
        from sim_vehicle.link_impairment import ImpairmentError, impairment_from_options

        try:
            seed = int(args.link_seed) if args.link_seed is not None else 0
        except ValueError:
            raise UsageError(f"--link-seed must be an integer >= 0, got {args.link_seed!r}") from None
        try:
            impairment_from_options(
                args.link_latency_ms,
                args.link_jitter_ms,
                args.link_loss,
                args.link_duplicate,
                args.link_reorder,
                seed,
            )
        except ImpairmentError as exc:
            raise UsageError(str(exc)) from None


def _setpoint_delay_s(args: argparse.Namespace) -> float:
    """``--setpoint-delay-ms``, else the bundled vehicle's link round trip [s].

    In lockstep the vehicle sends its state at period boundaries, so the DOWN delay counts in
    whole periods (``sim_vehicle.link_impairment``); the UP delay from the client's answer.
    """
    if args.setpoint_delay_ms is not None:
        return args.setpoint_delay_ms * 1e-3
    if args.link_latency_ms is None or args.connect:
        return 0.0
    from sim_vehicle.link_impairment import parse_directions

    down_ms, up_ms = parse_directions(args.link_latency_ms, "--link-latency-ms")
    if not args.realtime:
        period_ms = 1e3 / args.rate
        down_ms = math.ceil(down_ms / period_ms - 1e-9) * period_ms
    return (down_ms + up_ms) * 1e-3


def _make_controller(args: argparse.Namespace, params: VehicleParams) -> Any:
    """The ``--controller`` with its ``--gains`` / ``--poles`` for ``params`` (errors: UsageError)."""
    try:
        return make_controller(
            args.controller, params, gains_path=args.gains, poles_text=args.poles, rate_hz=args.rate
        )
    except ControllerChoiceError as exc:
        raise UsageError(str(exc)) from None


def _reference(args: argparse.Namespace) -> Trajectory:
    try:
        opts = parse_trajectory_options(args.trajectory_options)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    # a minimum-snap path's length is its segment times (or its speed), not --duration
    if args.duration is not None and args.trajectory != "minsnap" and "duration_s" not in opts:
        opts["duration_s"] = args.duration
    try:
        return make_trajectory(args.trajectory, **opts)
    except (TypeError, ValueError) as exc:
        hint = " (give options with --trajectory-options JSON)" if args.trajectory_options is None else ""
        raise UsageError(f"trajectory {args.trajectory}: {exc}{hint}") from None


def _sigterm(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def run(args: argparse.Namespace) -> int:
    """Entry point of ``ucfas-mav fly`` (SIGTERM is handled like Ctrl-C: clean stop, log finished)."""
    if threading.current_thread() is not threading.main_thread():
        return _run(args)
    previous = signal.signal(signal.SIGTERM, _sigterm)
    try:
        return _run(args)
    finally:
        signal.signal(signal.SIGTERM, previous)


def _run(args: argparse.Namespace) -> int:
    """With ``--json`` stdout carries the one JSON object only: anything else printed there
    (pymavlink prints connection retries and TCP resets) goes to stderr."""
    with AttachedHandler(_ConsoleHandler(args.quiet, progress=not args.json), logging.INFO):
        if not args.json:
            return _run_flight(args, sys.stdout)
        json_out = sys.stdout
        with contextlib.redirect_stdout(sys.stderr):
            return _run_flight(args, json_out)


def _fail(args: argparse.Namespace, code: int, message: str, json_out: Any, log: Path | None = None) -> int:
    """A failure before the flight: ``error:`` line on stderr; with --json a refused connection or
    handshake (exit 1) is also a JSON object, as a refusal during the flight is (bad arguments,
    exit 2, are not a run: stdout stays empty)."""
    print(f"error: {message}", file=sys.stderr)
    if log is not None and not args.json:
        print(f"log: {log}")
    if args.json and code != EXIT_USAGE:
        log_s = None if log is None else str(log)
        print(json.dumps({"ok": False, "exit_code": code, "message": message, "log": log_s}), file=json_out)
    return code


def _opening_metadata(
    args: argparse.Namespace, url: str, reference: Trajectory, config_text: str | None
) -> RunMetadata:
    """What the run is before the vehicle has said anything: the command's choices, the
    bundled vehicle's profile (and lockstep, which fly chose), the configuration file."""
    extra = {
        "settle_s": repr(args.settle),
        "controller": args.controller,
        "flight_envelope": json.dumps(
            {
                "max_tilt_deg": args.max_tilt,
                "max_altitude_m": args.max_altitude,
                "max_error_m": args.max_error,
            }
        ),
    }
    seed = None
    if not args.connect:
        extra["lockstep"] = str(not args.realtime)
        seed = _bundled_vehicle_config(args, extra)
    return RunMetadata(
        vehicle=_log_vehicle_name(args, None),
        connection=url,
        rate_hz=args.rate,
        trajectory={"name": args.trajectory, **_describe(reference)},
        config_toml=config_text,
        seed=seed,
        extra=extra,
    )


def _log_vehicle_name(args: argparse.Namespace, ident: VehicleIdentity | None) -> str:
    """The vehicle's name in the log's file name and metadata: ``sim`` for the bundled vehicle,
    else its flavor (``--autopilot`` until the heartbeat says, ``unknown`` without either)."""
    if ident is not None:
        return "sim" if ident.bundled else ident.flavor.value
    if not args.connect:
        return "sim"
    return args.autopilot or "unknown"


def _identity_record(ident: VehicleIdentity) -> dict[str, Any]:
    """The vehicle's identity for the ``run`` metadata (flavor by name; PX4's version decoded)."""
    out: dict[str, Any] = {f.name: getattr(ident, f.name) for f in dataclasses.fields(ident)}
    out["flavor"] = ident.flavor.value
    version = px4_version(ident.flight_sw_version) if ident.flavor.value == "px4" else None
    if version is not None:
        out["px4_version"] = ".".join(str(v) for v in version)
    return out


def _close_log(
    recorder: Recorder | None, code: int, message: str, *, abort_reason: str = "",
    counters: dict[str, Any] | None = None, **extra: str,
) -> RecorderSummary | None:
    """The run's outcome as the last ``run`` record, then the log finished; its summary."""
    if recorder is None:
        return None
    meta = recorder.metadata
    meta = dataclasses.replace(
        meta, exit_code=code, outcome=message, abort_reason=abort_reason, counters=counters,
        extra={**meta.extra, **extra},
    )
    recorder.update_metadata(meta)
    return recorder.close()


def _run_flight(args: argparse.Namespace, json_out: Any) -> int:
    try:
        _check_args(args)
        reference = _reference(args)
        user_params = None
        config_text = None
        if args.config:
            user_params = VehicleParams.load_toml(args.config)
            config_text = Path(args.config).read_text()
        _make_controller(args, user_params or VehicleParams.paper())  # bad gains fail before connecting
        live = _live_address(args)
        key = load_signing_key(args.signing_key) if args.signing_key else None
    except (UsageError, ParamsError, LinkError, SigningKeyError) as exc:
        return _fail(args, EXIT_USAGE, str(exc), json_out)
    fs: FlightSession | None = None
    recorder: Recorder | None = None
    result: FlightResult | None = None
    summary: RecorderSummary | None = None
    url = args.connect or ""
    wall0 = time.monotonic()
    stage = "connecting"  # what the run was doing, for an interrupt before the bridge's loop
    try:
        try:
            fs = open_session(
                args.connect, signing_key=key, signing_key_file=args.signing_key, lockstep=not args.realtime,
                vehicle_args=(("--profile", args.profile) if args.profile else ()) + _link_args(args),
            )
            url = fs.url
            vehicle = fs.vehicle
            if not args.no_record:  # open at once: every frame of the run, the handshake's too
                try:
                    recorder = new_log_recorder(
                        Path(args.logs), _log_vehicle_name(args, None),
                        _opening_metadata(args, url, reference, config_text), live=live,
                    )
                except RecorderError as exc:
                    return _fail(args, EXIT_USAGE, str(exc), json_out)
                if live is not None and not args.json:
                    print(f"live view: {live.url} (Foxglove: Open connection, Foxglove WebSocket)",
                          file=sys.stderr, flush=True)
                fs.record(recorder)  # frames, the gate's verdicts on heartbeats, the log lines
            if vehicle is not None:
                _LOG.info("bundled vehicle started (pid %s, %s)", vehicle.proc.pid,
                          "real time" if args.realtime else "lockstep")
            stage = "waiting for the vehicle's heartbeat"
            ident = fs.identify(args.heartbeat_timeout)
            stage = "identifying the vehicle"
            if recorder is not None:
                recorder.rename_for_vehicle(_log_vehicle_name(args, ident))
                recorder.update_metadata(dataclasses.replace(
                    recorder.metadata, vehicle=_log_vehicle_name(args, ident), autopilot=ident.name,
                    vehicle_identity=_identity_record(ident),
                ))
            if args.autopilot and ident.flavor.value != args.autopilot:
                raise HandshakeError(
                    f"--autopilot {args.autopilot}, but the vehicle's heartbeat says "
                    f"{ident.flavor.value} (autopilot id {ident.heartbeat_autopilot})"
                )
            _LOG.info("vehicle: %s (system %s, component %s)", ident.name, ident.system_id,
                      ident.component_id)
            stage = "reading the vehicle's parameters"
            res = fs.configure(
                rate_hz=args.rate,
                output_mode=args.output_mode,
                user_params=user_params,
                config_text=config_text,
                setpoint_delay_s=_setpoint_delay_s(args),
            )
        except (UsageError, SessionUsageError) as exc:
            _discard_log(recorder)
            return _fail(args, EXIT_USAGE, str(exc), json_out)
        except (HandshakeError, LinkError) as exc:
            if recorder is not None:
                recorder.log("error", str(exc))
            _close_log(recorder, EXIT_HANDSHAKE, str(exc), handshake_error=str(exc))
            return _fail(args, EXIT_HANDSHAKE, str(exc), json_out,
                         _kept_log(recorder, fs.link if fs is not None else None))
        stage = "checking the plan before takeoff"
        for note in res.notes:
            _LOG.warning(note)
        try:
            controller = _make_controller(args, res.params)
        except UsageError as exc:
            _discard_log(recorder)
            return _fail(args, EXIT_USAGE, str(exc), json_out)
        from ucfas_mav.feasibility.preflight import check_before_start
        from ucfas_mav.reference.plan import FlightPlan

        # the bundled vehicle stands at the NED origin; another is assumed below the reference's start
        start = (0.0, 0.0, 0.0) if vehicle is not None else (*reference.sample(0.0).position_ned_m[:2], 0.0)
        line, refusal = check_before_start(controller, res.params, FlightPlan(reference, start),
                                           strict=args.strict,
                                           note="" if vehicle is not None else f"assumed start {start}")
        _LOG.log(logging.INFO if refusal is None and line.startswith("pre-flight:") else logging.WARNING,
                 line)
        if recorder is not None:  # what the handshake taught: the model, the setpoints, the parameters
            recorder.update_metadata(_session_metadata(recorder.metadata, res, controller))
        if refusal is not None:
            _discard_log(recorder)
            return _fail(args, EXIT_USAGE, refusal, json_out)
        bridge_cfg = BridgeConfig(
            rate_hz=args.rate,
            guided_nogps=args.guided_nogps,
            stale_s=args.stale,
            plan=PlanOptions(),
            settle_s=args.settle,
            envelope=FlightEnvelope(
                max_tilt_rad=math.radians(args.max_tilt),
                max_altitude_m=args.max_altitude,
                max_tracking_error_m=args.max_error,
            ),
        )
        bridge = fs.bridge(
            controller,
            reference,
            bridge_cfg,
            record_step=recorder.step if recorder is not None else None,
            progress=_progress_line if sys.stderr.isatty() and not (args.quiet or args.json) else None,
        )
        if not (args.quiet or args.json):
            print(
                f"flying {args.trajectory} ({reference.duration_s:g} s) on the {ident.name} vehicle: "
                f"{res.mode.value}, {args.rate:g} Hz, {'lockstep' if res.setup.lockstep else 'real time'}",
                file=sys.stderr,
                flush=True,
            )
        stage = "starting the flight"
        result = bridge.run()
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM before the bridge's loop caught it
        message = f"interrupted before takeoff, while {stage}: nothing commanded"
        if recorder is not None:
            recorder.log("error", message)
        _close_log(recorder, EXIT_INTERRUPTED, message)
        return _fail(args, EXIT_INTERRUPTED, message, json_out,
                     _kept_log(recorder, fs.link if fs is not None else None))
    except Exception as exc:  # not foreseen: the log says so before the CLI's one error line
        if result is None:
            _close_log(recorder, EXIT_HANDSHAKE, f"unexpected failure ({type(exc).__name__}: {exc})")
        raise
    finally:
        if fs is not None:
            fs.close()
        if recorder is not None and result is not None:
            summary = _close_log(
                recorder, result.exit_code, result.message, abort_reason=result.abort_reason,
                counters={**result.counters, **_flight_counts(result)},
            )
        elif recorder is not None:  # an exception on its way out, or a failure above: finished
            recorder.close()
    _clear_progress()
    wall = time.monotonic() - wall0
    finished = summary.finished if summary is not None else None
    live_stats = summary.live if summary is not None else None
    log_path = recorder.path if recorder is not None else None
    _report(args, result, log_path, finished, wall, json_out, live_stats)
    return result.exit_code


def _session_metadata(meta: RunMetadata, res: Session, controller: Any) -> RunMetadata:
    """``meta`` with what the handshake and the session set-up found."""
    return dataclasses.replace(
        meta,
        output_mode=res.mode.value,
        controller_class=class_spec(type(controller)),
        controller_config=controller.to_config(),
        vehicle_params=res.params.to_dict(),
        config_toml=res.config_text,
        extra={
            **meta.extra,
            "lockstep": str(res.setup.lockstep),
            "period_us": str(res.setup.period_us),
            "vehicle_parameters": json.dumps(res.setup.params),
            "encoder": class_spec(type(res.encoder)),
        },
    )


def _flight_counts(r: FlightResult) -> dict[str, int]:
    """The flight's step counts, beside the link's counters in the outcome record."""
    return {
        "steps": r.steps,
        "fallback_steps": r.fallback_steps,
        "missed_periods": r.missed_periods,
        "state_gaps": r.state_gaps,
        "setpoint_gaps": r.setpoint_gaps,
        "superseded_states": r.superseded_states,
        "reengagements": r.reengagements,
    }


def _discard_log(recorder: Recorder | None) -> None:
    """Bad arguments for this vehicle (exit 2) are not a run: no log is left."""
    if recorder is not None:
        recorder.close()
        with contextlib.suppress(OSError):
            recorder.path.unlink()


def _kept_log(recorder: Recorder | None, link: MavLink | None) -> Path | None:
    """The log of a run that ended before flying, if the vehicle and the bridge exchanged
    anything (a log of nothing, no vehicle ever heard, is removed)."""
    if recorder is None:
        return None
    c = link.counters if link is not None else None
    if c is not None and c.rx_frames + c.tx_frames + c.rx_bad == 0:
        with contextlib.suppress(OSError):
            recorder.path.unlink()
        return None
    return recorder.path


_PROGRESS = {"active": False}


def _clear_progress() -> None:
    if _PROGRESS["active"]:
        print("\r\x1b[K", end="", file=sys.stderr, flush=True)
        _PROGRESS["active"] = False


def _progress_line(phase: Any, t_s: float, total_s: float, error_m: float) -> None:
    """One self-overwriting status line on a terminal (cleared before any other message)."""
    _PROGRESS["active"] = True
    end = ""
    print(
        f"\r  {phase.value:<8} {t_s:6.1f} / {total_s:.1f} s   position error {error_m:.2e} m ",
        end=end,
        file=sys.stderr,
        flush=True,
    )


def _bundled_vehicle_config(args: argparse.Namespace, extra: dict[str, str]) -> int | None:
    """Profile name and configuration of the bundled vehicle into ``extra``; its seed (wind and
    sensor noise), or None if the profile cannot be read here."""
    from sim_vehicle.config import ConfigError, VehicleConfig

    name = args.profile or "default"
    extra["vehicle_profile"] = name
    try:
        config = VehicleConfig.profile(name)
    except (ConfigError, OSError):
        return None
    extra["vehicle_config"] = json.dumps(config.to_dict())
    return int(config.seed)


def _describe(traj: Trajectory) -> dict[str, object]:
    describe = getattr(traj, "describe", None)
    return dict(describe()) if callable(describe) else {"duration_s": traj.duration_s}


def _fmt(x: float, unit: str) -> str:
    return "n/a" if x is None or not math.isfinite(x) else f"{x:.3g} {unit}"


def _report(
    args: argparse.Namespace,
    r: FlightResult,
    log_path: Path | None,
    finished: bool | None,
    wall_s: float,
    json_out: Any = None,
    live: live_view.LiveStats | None = None,
) -> None:
    m = r.metrics
    out: dict[str, Any] = {
        "ok": r.exit_code == 0,
        "exit_code": r.exit_code,
        "message": r.message,
        "controller": args.controller,
        "position_rms_m": m.position_rms_m if m else None,
        "position_max_m": m.position_max_m if m else None,
        "axis_rms_m": list(m.axis_rms_m) if m else None,
        "yaw_rms_rad": m.yaw_rms_rad if m else None,
        "yaw_max_rad": m.yaw_max_rad if m else None,
        "saturated_s": m.saturated_s if m else None,
        "settle_s": m.settle_s if m else args.settle,
        "track_samples": m.samples if m else 0,
        **(
            {"true_position_rms_m": m.true_position_rms_m, "true_position_max_m": m.true_position_max_m,
             "true_samples": m.true_samples}
            if m is not None and m.true_position_rms_m is not None
            else {}
        ),
        "latency_p50_ms": r.latency_percentile_ms(50),
        "latency_p99_ms": r.latency_percentile_ms(99),
        "latency_max_ms": r.latency_percentile_ms(100),
        "compute_p99_ms": r.compute_percentile_ms(99),
        "link_rtt_p50_ms": r.link_rtt_s.percentile(50) * 1e3,
        "link_rtt_max_ms": r.link_rtt_s.percentile(100) * 1e3,
        "link_rtt_samples": r.link_rtt_s.count,
        "max_setpoint_gap_armed_ms": r.max_setpoint_gap_s * 1e3,
        "max_setpoint_gap_phase": r.max_setpoint_gap_phase or None,
        "steps": r.steps,
        "missed_periods": r.missed_periods,
        "state_gaps": r.state_gaps,
        "superseded_states": r.superseded_states,
        "setpoint_gaps": r.setpoint_gaps,
        "fallback_steps": r.fallback_steps,
        "reengagements": r.reengagements,
        "flight_time_s": r.flight_time_s,
        "wall_time_s": wall_s,
        "loop_wall_s": r.loop_wall_s,
        "steps_per_s": r.steps / r.loop_wall_s if r.loop_wall_s > 0 else None,
        "log": str(log_path) if log_path is not None else None,
        "log_finished": finished,
        "counters": r.counters,
        **({"live": live.as_dict()} if live is not None else {}),
    }
    out = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in out.items()}
    if args.json:
        print(json.dumps(out), file=json_out or sys.stdout)
    else:
        if m:
            print(
                f"tracking ({m.samples} samples after {m.settle_s:g} s): position RMS "
                f"{_fmt(m.position_rms_m, 'm')}, max {_fmt(m.position_max_m, 'm')}; yaw RMS "
                f"{_fmt(m.yaw_rms_rad, 'rad')}; saturated {m.saturated_s:.2f} s"
            )
            if m.true_position_rms_m is not None:
                print(
                    f"true tracking (ground truth, {m.true_samples} samples): position RMS "
                    f"{_fmt(m.true_position_rms_m, 'm')}, max {_fmt(m.true_position_max_m, 'm')}"
                )
        print(
            f"loop: {r.steps} steps in {r.loop_wall_s:.1f} s wall; latency p50 "
            f"{_fmt(r.latency_percentile_ms(50), 'ms')}, p99 {_fmt(r.latency_percentile_ms(99), 'ms')}; "
            f"missed periods {r.missed_periods}; link round trip (TIMESYNC) p50 "
            f"{_fmt(r.link_rtt_s.percentile(50) * 1e3, 'ms')}; longest setpoint gap while armed "
            f"{r.max_setpoint_gap_s * 1e3:.1f} ms"
        )
        if log_path is not None:
            print(f"log: {log_path}" + ("" if finished else " (NOT finished: run `ucfas-mav log recover`)"))
        if live is not None:
            print(live.describe())
    if r.exit_code != 0:
        print(f"error: {r.message}", file=sys.stderr)
    elif not args.json and not args.quiet:
        print(r.message, file=sys.stderr)
