"""``ucfas-mav fly``: fly a reference with the UC-FAS controller over MAVLink.

With no arguments: starts the bundled vehicle (``python -m sim_vehicle``) as a
subprocess in lockstep on free local UDP ports, flies the paper's spiral (100 s at
250 Hz, thrust-torque setpoints), records every frame and step into ``logs/``, prints a
summary and exits 0. ``--connect URL`` flies an external PX4 or ArduPilot endpoint in
real time instead (``--config`` gives its mass and inertia).

Exit codes: 0 flight complete; 1 connection or handshake failure (refusals included);
2 bad arguments; 3 flight aborted (stale state, vehicle lost, mode taken away);
130 interrupted (Ctrl-C).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import shlex
import signal
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ucfas_mav.core.metrics import DEFAULT_SETTLE_S
from ucfas_mav.core.params import ParamsError, VehicleParams
from ucfas_mav.flight.bridge import EXIT_HANDSHAKE, Bridge, BridgeConfig, FlightResult
from ucfas_mav.log.recorder import Direction, Recorder, RecorderError, RunMetadata, new_log_recorder
from ucfas_mav.mavlink.autopilot import Autopilot, Flavor, HandshakeError, VehicleIdentity, VehicleSetup
from ucfas_mav.mavlink.link import LinkError, MavLink, load_signing_key, mavlink
from ucfas_mav.mavlink.rate_inversion import (
    PX4_RATE_PARAMS,
    PX4_ROTOR_FIELDS,
    RateLoopModel,
    RateSetpointInverter,
)
from ucfas_mav.mavlink.setpoints import OutputMode, RatesThrustEncoder, SetpointEncoder, ThrustTorqueEncoder
from ucfas_mav.reference.plan import PlanOptions
from ucfas_mav.reference.trajectories import TRAJECTORY_NAMES, Trajectory, make_trajectory

EXIT_USAGE = 2
_BUNDLED_REQUIRED = ("UCF_THR_MAX", "UCF_TRQ_MAX_X", "UCF_TRQ_MAX_Y", "UCF_TRQ_MAX_Z", "SIM_LOCKSTEP")
_BUNDLED_MODEL = ("UCF_MASS", "UCF_IXX", "UCF_IYY", "UCF_IZZ", "UCF_GRAVITY")
_BUNDLED_OPTIONAL = _BUNDLED_MODEL


#: Bound on rate setpoints sent to a PID rate loop [rad/s] (720 deg/s, PX4 MC_ACRO_R_MAX's range).
_PID_RATE_SETPOINT_MAX_RADPS = (4.0 * math.pi, 4.0 * math.pi, 4.0 * math.pi)
#: PX4's default IMU_GYRO_RATEMAX [Hz] (``imu_gyro_parameters.yaml``), used when it is not reported.
_PX4_GYRO_RATEMAX_HZ = 400.0


def px4_version(flight_sw_version: int | None) -> tuple[int, int, int] | None:
    """(major, minor, patch) of an AUTOPILOT_VERSION flight_sw_version (PX4: 0xMMmmpp<type>)."""
    if flight_sw_version is None or flight_sw_version <= 0:
        return None
    v = int(flight_sw_version)
    return ((v >> 24) & 0xFF, (v >> 16) & 0xFF, (v >> 8) & 0xFF)


def thrust_torque_refusal(ident: VehicleIdentity) -> str | None:
    """Why ``--output-mode thrust-torque`` cannot fly ``ident`` (None: it can)."""
    if ident.bundled:
        return None
    if ident.flavor is Flavor.ARDUPILOT:
        return ("ArduPilot has no SET_ACTUATOR_CONTROL_TARGET handler: thrust-torque would not fly; "
                "use --output-mode rates-thrust")
    ver = px4_version(ident.flight_sw_version)
    if ver is None or ver[:2] >= (1, 14):
        shown = "" if ver is None else f" (v{ver[0]}.{ver[1]}.{ver[2]})"
        return (f"PX4 v1.14 and later{shown} accept SET_ACTUATOR_CONTROL_TARGET and ignore it (the "
                "actuator_controls interface was removed): use --output-mode rates-thrust")
    return ("thrust-torque needs the bundled vehicle's actuator scales (UCF_THR_MAX, UCF_TRQ_MAX_*), "
            f"which PX4 v{ver[0]}.{ver[1]} does not report; use --output-mode rates-thrust")


def _read_rate_loop(ap: Autopilot, ident: VehicleIdentity, weight_n: float, hover: float,
                    bundled_rate_hz: float | None) -> tuple[RateLoopModel | None, dict[str, float]]:
    """The autopilot's rate loop from its parameters (None: an ideal loop, or none known)."""
    if ident.flavor is not Flavor.PX4:
        return None, {}
    got = ap.read_params((), optional=("CA_ROTOR_COUNT", "IMU_GYRO_RATEMAX"))
    count = int(got.get("CA_ROTOR_COUNT", 4))
    if not 4 <= count <= 12:
        raise HandshakeError(f"CA_ROTOR_COUNT {count}: the rates-thrust conversion needs 4 to 12 rotors")
    rotor_names = [f"CA_ROTOR{i}_{f}" for i in range(count) for f in PX4_ROTOR_FIELDS]
    got.update(ap.read_params(rotor_names[:0], optional=(*PX4_RATE_PARAMS, *rotor_names)))
    rate_hz = got.get("IMU_GYRO_RATEMAX", bundled_rate_hz or _PX4_GYRO_RATEMAX_HZ)
    try:
        model = RateLoopModel.from_px4_params(got, loop_rate_hz=rate_hz, weight_n=weight_n,
                                              hover_thrust=hover, rotor_count=count)
    except ValueError as exc:
        raise HandshakeError(f"cannot model the autopilot's rate loop: {exc}") from None
    return model, got


class UsageError(ValueError):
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
    p.add_argument("--logs", default="logs", metavar="DIR", help="log directory (default logs/)")
    p.add_argument("--no-record", action="store_true", help="do not write a log")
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
        help="state age that starts the hold-level fallback [s] (default 0.1 real time, 0.6 lockstep)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object with the results")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress messages")
    p.set_defaults(func=run)


# --- the bundled vehicle subprocess --------------------------------------------------


def _die_with_parent() -> None:
    """In the child before exec (Linux): SIGTERM when the bridge process dies, even by SIGKILL."""
    import ctypes

    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


class BundledVehicle:
    """``python -m sim_vehicle`` in a subprocess on free local ports (own session, so a
    Ctrl-C reaches only the bridge, which then commands LAND).

    Args:
        client_port: the UDP port the bridge listens on (the vehicle sends there).
        lockstep: start with ``--lockstep``.
        signing_key_file: passed as ``--signing-key``.
        extra_args: more ``sim_vehicle`` arguments.
    """

    def __init__(
        self,
        client_port: int,
        *,
        lockstep: bool,
        signing_key_file: str | None = None,
        extra_args: tuple[str, ...] = (),
    ) -> None:
        cmd = [
            sys.executable,
            "-m",
            "sim_vehicle",
            "--bind-host",
            "127.0.0.1",
            "--bind-port",
            "0",
            "--remote-host",
            "127.0.0.1",
            "--remote-port",
            str(client_port),
            "--quiet",
        ]
        if lockstep:
            cmd.append("--lockstep")
        if signing_key_file:
            cmd += ["--signing-key", signing_key_file]
        cmd += list(extra_args)
        self.command = cmd
        self._stderr = tempfile.TemporaryFile()  # noqa: SIM115 - closed in stop()
        try:
            self.proc = subprocess.Popen(
                cmd,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=self._stderr,
                start_new_session=True,
                preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
            )
        except OSError as exc:
            self._stderr.close()
            raise LinkError(f"cannot start the bundled vehicle ({shlex.join(cmd)}): {exc}") from exc

    def stderr_tail(self, lines: int = 5) -> str:
        """The last lines the vehicle wrote to stderr."""
        try:
            self._stderr.seek(0)
            text = self._stderr.read().decode("utf-8", "replace").strip().splitlines()
        except (OSError, ValueError):
            return ""
        return " | ".join(text[-lines:])

    def startup_failure(self) -> str | None:
        """A message if the vehicle process has already exited (before the handshake), else None."""
        code = self.proc.poll()
        if code is None:
            return None
        return f"the bundled vehicle exited with code {code}: {self.stderr_tail() or 'no output'}"

    def watchdog(self) -> str | None:
        """A message if the vehicle process has exited, else None."""
        code = self.proc.poll()
        if code is None:
            return None
        how = f"was killed by signal {-code}" if code < 0 else f"exited with code {code}"
        tail = self.stderr_tail(2)
        return f"the bundled vehicle {how} mid-flight" + (f" ({tail})" if tail and code > 0 else "")

    def stop(self, timeout_s: float = 5.0) -> None:
        """SIGTERM, then SIGKILL if it does not exit (idempotent)."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout_s)
        with contextlib.suppress(OSError):
            self._stderr.close()


# --- frames before the recorder opens ------------------------------------------------


class _Tap:
    """Buffers frames until the recorder exists (its metadata needs the handshake's results)."""

    def __init__(self) -> None:
        self.buffer: list[tuple[Direction, bytes, int, Any]] = []
        self.recorder: Recorder | None = None
        self.enabled = True

    def __call__(self, direction: Direction, raw: bytes, t_ns: int, msg: Any) -> None:
        if self.recorder is not None:
            self.recorder.frame(direction, raw, t_ns, msg)
        elif self.enabled:
            self.buffer.append((direction, raw, t_ns, msg))

    def attach(self, recorder: Recorder) -> None:
        for item in self.buffer:
            recorder.frame(*item)
        self.buffer.clear()
        self.recorder = recorder


# --- console --------------------------------------------------------------------------


class _Console:
    """Progress and warnings to stderr; everything to the recorder's log too."""

    def __init__(self, quiet: bool, progress: bool) -> None:
        self.quiet = quiet
        self.progress = progress and not quiet
        self.recorder: Recorder | None = None
        self.pending: list[tuple[str, str, int]] = []

    def __call__(self, level: str, text: str) -> None:
        _clear_progress()
        if self.recorder is not None:
            self.recorder.log(level, text)
        else:
            self.pending.append((level, text, time.time_ns()))
        if level in ("warning", "error"):
            if level == "warning" and self.quiet:
                return
            if level == "error":
                return  # the final error line is printed once by run()
            print(f"warning: {text}", file=sys.stderr, flush=True)
        elif self.progress:
            print(f"  {text}", file=sys.stderr, flush=True)

    def attach(self, recorder: Recorder) -> None:
        for level, text, t_ns in self.pending:
            recorder.log(level, text, t_ns)
        self.pending.clear()
        self.recorder = recorder


# --- run --------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Resolved:
    params: VehicleParams
    encoder: SetpointEncoder
    mode: OutputMode
    setup: VehicleSetup
    config_text: str | None


def _check_args(args: argparse.Namespace) -> None:
    if not (math.isfinite(args.rate) and 1.0 <= args.rate <= 1000.0):
        raise UsageError(f"--rate must be between 1 and 1000 Hz, got {args.rate:g}")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UsageError(f"--duration must be a positive number of seconds, got {args.duration:g}")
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


def _reference(args: argparse.Namespace) -> Trajectory:
    opts: dict[str, object] = {}
    if args.duration is not None:
        opts["duration_s"] = args.duration
    try:
        return make_trajectory(args.trajectory, **opts)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


def _resolve(
    args: argparse.Namespace,
    ap: Autopilot,
    ident: VehicleIdentity,
    user_params: VehicleParams | None,
    config_text: str | None,
) -> _Resolved:
    """Parameters, output mode, encoder and streams for the identified vehicle."""
    period_us = round(1e6 / args.rate)
    if ident.bundled:
        vp = ap.read_params(_BUNDLED_REQUIRED, optional=_BUNDLED_OPTIONAL)
        lockstep = vp["SIM_LOCKSTEP"] >= 0.5
        thr_max = vp["UCF_THR_MAX"]
        trq_max = (vp["UCF_TRQ_MAX_X"], vp["UCF_TRQ_MAX_Y"], vp["UCF_TRQ_MAX_Z"])
        hover_name = "MOT_THST_HOVER" if ident.flavor is Flavor.ARDUPILOT else "MPC_THR_HOVER"
        hover = ap.read_params((hover_name,))[hover_name]
        vp[hover_name] = hover
        if user_params is not None:
            mass, g, inertia = user_params.mass_kg, user_params.gravity_mps2, user_params.inertia_kgm2
        elif all(k in vp for k in _BUNDLED_MODEL):
            mass, g = vp["UCF_MASS"], vp["UCF_GRAVITY"]
            inertia = (vp["UCF_IXX"], vp["UCF_IYY"], vp["UCF_IZZ"])
        else:
            raise HandshakeError("the bundled vehicle did not report UCF_MASS / UCF_I*; pass --config")
        try:
            params = VehicleParams(
                mass_kg=mass,
                gravity_mps2=g,
                inertia_kgm2=inertia,
                thrust_min_n=0.0,
                thrust_max_n=thr_max,
                torque_max_nm=trq_max,
            )
        except ParamsError as exc:
            raise HandshakeError(f"the vehicle's parameters are unusable: {exc}") from None
        mode = OutputMode(args.output_mode or OutputMode.THRUST_TORQUE.value)
    else:
        lockstep = False
        if user_params is None:
            raise UsageError(
                f"--config FILE.toml (mass, inertia, thrust and torque limits) is required to fly "
                f"{ident.flavor.value}: the bridge cannot read them from the autopilot"
            )
        params = user_params
        if ident.flavor is Flavor.PX4:
            vp = ap.read_params(("MPC_THR_HOVER",))
            hover = vp["MPC_THR_HOVER"]
        else:
            vp = ap.read_params(("MOT_THST_HOVER", "GUID_OPTIONS"))
            hover = vp["MOT_THST_HOVER"]
            if not int(vp["GUID_OPTIONS"]) & 8:
                raise HandshakeError(
                    "ArduPilot GUID_OPTIONS bit 3 is not set: SET_ATTITUDE_TARGET thrust would "
                    "mean climb rate; set GUID_OPTIONS |= 8 (thrust as thrust) and retry"
                )
        mode = OutputMode(args.output_mode or OutputMode.RATES_THRUST.value)
        refusal = thrust_torque_refusal(ident)
        if mode is OutputMode.THRUST_TORQUE and refusal is not None:
            raise UsageError(refusal)
        thr_max, trq_max = params.thrust_max_n, params.torque_max_nm
    if lockstep and period_us < 1000:
        raise UsageError("lockstep runs at most 1000 Hz (time_boot_ms has millisecond resolution)")
    if not 0.0 < hover < 1.0:
        raise HandshakeError(f"vehicle hover thrust {hover} is not in (0, 1)")
    encoder: SetpointEncoder
    if mode is OutputMode.THRUST_TORQUE:
        encoder = ThrustTorqueEncoder(thr_max, trq_max, params.weight_n)
    else:
        model = None
        ideal = False
        if ident.bundled:
            extra = ap.read_params((), optional=("SIM_RATE_IDEAL", "SIM_PHYS_RATE"))
            vp.update(extra)
            ideal = extra.get("SIM_RATE_IDEAL", 0.0) >= 0.5
        if not ideal:
            model, loop_params = _read_rate_loop(ap, ident, params.weight_n, hover, vp.get("SIM_PHYS_RATE"))
            vp.update(loop_params)
        if model is None:
            encoder = RatesThrustEncoder(
                params.mass_kg, params.gravity_mps2, params.inertia_kgm2, hover, period_us * 1e-6
            )
        else:
            inverter = RateSetpointInverter(model, params.inertia_kgm2, _PID_RATE_SETPOINT_MAX_RADPS)
            encoder = RatesThrustEncoder(
                params.mass_kg, params.gravity_mps2, params.inertia_kgm2, hover, period_us * 1e-6,
                rate_max_radps=_PID_RATE_SETPOINT_MAX_RADPS, inverter=inverter,
            )
    ap.set_message_interval(mavlink.MAVLINK_MSG_ID_ATTITUDE, period_us, name="ATTITUDE")
    ap.set_message_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, period_us, name="LOCAL_POSITION_NED")
    setup = VehicleSetup(identity=ident, params=dict(vp), lockstep=lockstep, period_us=period_us)
    return _Resolved(params, encoder, mode, setup, config_text)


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


def _record_refusal(
    args: argparse.Namespace, tap: _Tap, console: _Console, url: str, ap: Autopilot | None, message: str
) -> Path | None:
    """A handshake refused after frames were exchanged: those frames and the reason go to a
    log too (every run leaves one), with what is known of the vehicle."""
    if args.no_record or not tap.buffer:
        return None
    ident = ap.identity if ap is not None else None
    name = "unknown" if ident is None else ("sim" if ident.bundled else ident.flavor.value)
    meta = RunMetadata(
        vehicle=name,
        connection=url,
        autopilot="" if ident is None else ident.name,
        rate_hz=args.rate,
        trajectory={"name": args.trajectory},
        extra={"handshake_error": message},
    )
    try:
        recorder = new_log_recorder(Path(args.logs), name, meta)
    except RecorderError:
        return None
    path = recorder.path
    tap.attach(recorder)
    console.attach(recorder)
    recorder.log("error", message)
    tap.recorder, tap.enabled, console.recorder = None, False, None
    recorder.close()
    return path


def _run_flight(args: argparse.Namespace, json_out: Any) -> int:
    try:
        _check_args(args)
        reference = _reference(args)
        user_params = None
        config_text = None
        if args.config:
            user_params = VehicleParams.load_toml(args.config)
            config_text = Path(args.config).read_text()
        key = load_signing_key(args.signing_key) if args.signing_key else None
    except (UsageError, ParamsError, LinkError) as exc:
        return _fail(args, EXIT_USAGE, str(exc), json_out)
    console = _Console(args.quiet, progress=not args.json)
    tap = _Tap()
    if args.no_record:
        tap.enabled = False
    vehicle: BundledVehicle | None = None
    link: MavLink | None = None
    recorder: Recorder | None = None
    result: FlightResult | None = None
    log_path: Path | None = None
    ap: Autopilot | None = None
    url = args.connect or ""
    wall0 = time.monotonic()
    try:
        try:
            if args.connect:
                url = args.connect
                link = MavLink(url, signing_key=key, tap=tap)
            else:
                link = MavLink("udpin:127.0.0.1:0", signing_key=key, tap=tap)
                url = f"udpin:127.0.0.1:{link.local_port}"
                vehicle = BundledVehicle(
                    link.local_port or 0,
                    lockstep=not args.realtime,
                    signing_key_file=args.signing_key,
                    extra_args=("--profile", args.profile) if args.profile else (),
                )
                console(
                    "info",
                    f"bundled vehicle started (pid {vehicle.proc.pid}, "
                    f"{'real time' if args.realtime else 'lockstep'})",
                )
            ap = Autopilot(link, log=console)
            _, _, hb = ap.wait_heartbeat(
                args.heartbeat_timeout, abort=vehicle.startup_failure if vehicle is not None else None
            )
            ident = ap.identify(hb)
            if args.autopilot and ident.flavor.value != args.autopilot:
                raise HandshakeError(
                    f"--autopilot {args.autopilot}, but the vehicle's heartbeat says "
                    f"{ident.flavor.value} (autopilot id {ident.heartbeat_autopilot})"
                )
            console(
                "info", f"vehicle: {ident.name} (system {ident.system_id}, component {ident.component_id})"
            )
            res = _resolve(args, ap, ident, user_params, config_text)
        except UsageError as exc:
            return _fail(args, EXIT_USAGE, str(exc), json_out)
        except (HandshakeError, LinkError) as exc:
            refused = _record_refusal(args, tap, console, url, ap, str(exc))
            return _fail(args, EXIT_HANDSHAKE, str(exc), json_out, refused)
        from ucfas_mav.control.ucfas import UCFASController
        from ucfas_mav.core.gains import UCFASGains

        controller = UCFASController(res.params, UCFASGains.paper())
        bridge_cfg = BridgeConfig(
            rate_hz=args.rate,
            guided_nogps=args.guided_nogps,
            stale_s=args.stale,
            plan=PlanOptions(),
            settle_s=args.settle,
        )
        if not args.no_record:
            name = "sim" if ident.bundled else ident.flavor.value
            extra = {
                "lockstep": str(res.setup.lockstep),
                "period_us": str(res.setup.period_us),
                "vehicle_parameters": json.dumps(res.setup.params),
                "settle_s": repr(args.settle),
            }
            seed = _bundled_vehicle_config(args, extra) if vehicle is not None else None
            meta = RunMetadata(
                vehicle=name,
                connection=url,
                autopilot=ident.name,
                output_mode=res.mode.value,
                rate_hz=args.rate,
                trajectory={"name": args.trajectory, **_describe(reference)},
                controller_class=f"{type(controller).__module__}:{type(controller).__qualname__}",
                controller_config=controller.to_config(),
                vehicle_params=res.params.to_dict(),
                config_toml=res.config_text,
                seed=seed,
                extra=extra,
            )
            try:
                recorder = new_log_recorder(Path(args.logs), name, meta)
            except RecorderError as exc:
                return _fail(args, EXIT_USAGE, str(exc), json_out)
            log_path = recorder.path
            tap.attach(recorder)
            console.attach(recorder)
        bridge = Bridge(
            ap,
            res.setup,
            controller,
            res.params,
            res.encoder,
            reference,
            bridge_cfg,
            record_step=recorder.step if recorder is not None else None,
            log=console,
            watchdog=vehicle.watchdog if vehicle is not None else None,
            progress=_progress_line if sys.stderr.isatty() and not (args.quiet or args.json) else None,
        )
        if not (args.quiet or args.json):
            print(
                f"flying {args.trajectory} ({reference.duration_s:g} s) on the {ident.name} vehicle: "
                f"{res.mode.value}, {args.rate:g} Hz, {'lockstep' if res.setup.lockstep else 'real time'}",
                file=sys.stderr,
                flush=True,
            )
        result = bridge.run()
    finally:
        if link is not None:
            link.close()
        if vehicle is not None:
            vehicle.stop()
        summary = recorder.close() if recorder is not None else None
    _clear_progress()
    wall = time.monotonic() - wall0
    finished = summary.finished if summary is not None else None
    _report(args, result, log_path, finished, wall, json_out)
    return result.exit_code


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
) -> None:
    m = r.metrics
    out: dict[str, Any] = {
        "ok": r.exit_code == 0,
        "exit_code": r.exit_code,
        "message": r.message,
        "position_rms_m": m.position_rms_m if m else None,
        "position_max_m": m.position_max_m if m else None,
        "axis_rms_m": list(m.axis_rms_m) if m else None,
        "yaw_rms_rad": m.yaw_rms_rad if m else None,
        "yaw_max_rad": m.yaw_max_rad if m else None,
        "saturated_s": m.saturated_s if m else None,
        "settle_s": m.settle_s if m else args.settle,
        "track_samples": m.samples if m else 0,
        "latency_p50_ms": r.latency_percentile_ms(50),
        "latency_p99_ms": r.latency_percentile_ms(99),
        "latency_max_ms": r.latency_percentile_ms(100),
        "compute_p99_ms": float(_pct(r.compute_s, 99) * 1e3),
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
        print(
            f"loop: {r.steps} steps in {r.loop_wall_s:.1f} s wall; latency p50 "
            f"{_fmt(r.latency_percentile_ms(50), 'ms')}, p99 {_fmt(r.latency_percentile_ms(99), 'ms')}; "
            f"missed periods {r.missed_periods}"
        )
        if log_path is not None:
            print(f"log: {log_path}" + ("" if finished else " (NOT finished: run `ucfas-mav log recover`)"))
    if r.exit_code != 0:
        print(f"error: {r.message}", file=sys.stderr)
    elif not args.json and not args.quiet:
        print(r.message, file=sys.stderr)


def _pct(a: Any, q: float) -> float:
    import numpy as np

    return float(np.percentile(a, q)) if len(a) else float("nan")
