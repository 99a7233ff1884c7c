"""``sim-vehicle`` / ``python -m sim_vehicle``: run the bundled SITL quadrotor.

Prints one line saying where it listens, e.g.::

    sim-vehicle: listening on udp 0.0.0.0:14580, sending to 127.0.0.1:14540

then serves until SIGINT or SIGTERM (exit 0, counters in a STATUSTEXT and in
``--stats-json FILE``). User errors print ``error: ...`` on stderr and exit 2.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import signal
import socket
import sys
import traceback
from pathlib import Path

from sim_vehicle import __version__


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sim-vehicle",
        description="Software-in-the-loop quadrotor speaking MAVLink 2 like PX4 (or ArduCopter). "
        "Default link: PX4 SITL offboard convention, bind UDP 14580, send to 127.0.0.1:14540, "
        "then answer whoever writes (connect with udpin:0.0.0.0:14540).",
    )
    link = p.add_argument_group("link")
    link.add_argument("--bind-host", default="0.0.0.0", help="UDP address to bind (default 0.0.0.0)")
    link.add_argument(
        "--bind-port", type=int, default=14580, help="UDP port to bind (default 14580; 0 = any)"
    )
    link.add_argument("--remote-host", default="127.0.0.1", help="where to send until a client writes")
    link.add_argument("--remote-port", type=int, default=14540, help="port to send to (default 14540)")
    link.add_argument(
        "--connection",
        metavar="URL",
        help="any pymavlink connection string instead of the UDP pair (e.g. tcpin:0.0.0.0:5760)",
    )
    link.add_argument(
        "--signing-key",
        metavar="FILE",
        type=Path,
        help="MAVLink 2 signing key (32 raw bytes or 64 hex digits): sign everything sent, "
        "refuse unsigned or wrongly signed setpoints, commands, SET_MODE, PARAM_SET",
    )
    lossy = p.add_argument_group(
        "lossy link",
        "A seeded model of an imperfect network between the vehicle and its client. Each option "
        "takes VALUE (both directions) or DOWN,UP (DOWN: vehicle->client telemetry, UP: "
        "client->vehicle setpoints and commands). Delays run on vehicle time in lockstep "
        "(reproducible), on the wall clock in real time. All zero (the default): a perfect link.",
    )
    lossy.add_argument("--link-latency-ms", metavar="MS", help="one-way delay [ms]")
    lossy.add_argument(
        "--link-jitter-ms", metavar="MS", help="delay spread: uniform in latency +- jitter [ms], in order"
    )
    lossy.add_argument("--link-loss", metavar="P", help="probability a datagram is lost [0, 1]")
    lossy.add_argument("--link-duplicate", metavar="P", help="probability a datagram arrives twice [0, 1]")
    lossy.add_argument(
        "--link-reorder", metavar="P", help="probability a datagram arrives after the next one [0, 1]"
    )
    lossy.add_argument("--link-seed", type=int, default=0, metavar="N", help="seed of the link's draws")
    veh = p.add_argument_group("vehicle")
    veh.add_argument(
        "--config", metavar="FILE.toml", type=Path, help="vehicle configuration (VehicleConfig TOML)"
    )
    veh.add_argument(
        "--profile",
        default="default",
        help="shipped vehicle profile (default, realistic) when --config is not given",
    )
    veh.add_argument(
        "--autopilot",
        choices=("px4", "ardupilot"),
        default="px4",
        help="which autopilot to impersonate (heartbeat id, modes, timeouts)",
    )
    veh.add_argument(
        "--autopilot-version",
        metavar="X.Y.Z",
        help="firmware version reported in AUTOPILOT_VERSION and acted as (default: PX4 1.17.0, "
        "ArduCopter 4.6.3; suffixes -rcN, -betaN, -alphaN, -dev)",
    )
    veh.add_argument(
        "--identity",
        choices=("bundled", "autopilot"),
        default="bundled",
        help="bundled (default): the bundled vehicle's own AUTOPILOT_VERSION ids, its thrust/torque "
        "path (SET_ACTUATOR_CONTROL_TARGET) always on; autopilot: ids 0/0 as PX4 SITL and the message "
        "handled as that firmware does (PX4 <= 1.13 acts on it, PX4 >= 1.14 and ArduCopter ignore it)",
    )
    veh.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="set a parameter at start-up (repeatable; read-only ones too), e.g. GUID_OPTIONS=8",
    )
    veh.add_argument(
        "--physics-rate", type=float, metavar="HZ", help="physics rate (default: the config's, 1000)"
    )
    veh.add_argument("--seed", type=int, help="seed of wind and sensor noise (default: the config's)")
    veh.add_argument(
        "--rate-loop",
        choices=("autopilot", "ideal"),
        default="autopilot",
        help="what flies SET_ATTITUDE_TARGET body rates: the autopilot's PID rate loop (default) or "
        "'ideal', a deadbeat inversion of the rigid body over one control period (parameter SIM_RATE_IDEAL)",
    )
    tim = p.add_argument_group("timing")
    tim.add_argument(
        "--lockstep",
        action="store_true",
        help="advance one control period (the ATTITUDE interval, 4 ms) per setpoint received",
    )
    tim.add_argument(
        "--lockstep-timeout",
        type=float,
        default=2.0,
        metavar="S",
        help="wall-clock silence after which a lockstep vehicle free-runs (default 2)",
    )
    out = p.add_argument_group("output")
    out.add_argument(
        "--record",
        nargs="?",
        const=Path("logs"),
        type=Path,
        metavar="DIR",
        help="record the vehicle's side of the link to DIR/YYYYmmdd-HHMMSS_sim-vehicle.mcap "
        "(default DIR: logs)",
    )
    out.add_argument(
        "--live",
        metavar="[HOST:]PORT",
        help="with --record: also serve what is recorded over the Foxglove WebSocket protocol as it "
        "happens (open ws://HOST:PORT in Foxglove; HOST defaults to 127.0.0.1; needs "
        "pip install 'ucfas-mav[live]')",
    )
    out.add_argument(
        "--stats-json", type=Path, metavar="FILE", help="write counters and run statistics on exit"
    )
    out.add_argument("--quiet", action="store_true", help="print only the listening line and errors")
    p.add_argument("--version", action="version", version=f"sim-vehicle {__version__}")
    return p


def _version_ok(text: str | None) -> bool:
    from sim_vehicle.services import FirmwareVersion

    if text is None:
        return True
    try:
        FirmwareVersion.parse(text)
    except ValueError:
        return False
    return True


def _error(text: str) -> int:
    print(f"error: {text}", file=sys.stderr, flush=True)
    return 2


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``sim-vehicle``; returns the exit code."""
    args = build_parser().parse_args(argv)
    from sim_vehicle.config import ConfigError, VehicleConfig
    from sim_vehicle.mavlink_io import (
        ImpairedTransport,
        LinkCounters,
        MavEndpoint,
        PymavlinkTransport,
        UdpTransport,
    )
    from sim_vehicle.modes import Profile
    from sim_vehicle.server import PROTECTED_IDS, ServerOptions, VehicleServer
    from ucfas_mav.mavlink.signing import load_signing_key

    try:
        config = VehicleConfig.load_toml(args.config) if args.config else VehicleConfig.profile(args.profile)
        if args.seed is not None:
            if args.seed < 0:
                return _error(f"--seed must be >= 0, got {args.seed}")
            config = config.with_(seed=args.seed)
    except ConfigError as exc:
        return _error(str(exc))
    if args.physics_rate is not None and not 10.0 <= args.physics_rate <= 100_000.0:
        return _error(f"--physics-rate must be in [10, 100000] Hz, got {args.physics_rate}")
    if not args.lockstep_timeout > 0.0:
        return _error(f"--lockstep-timeout must be > 0, got {args.lockstep_timeout}")
    for name in ("bind_port", "remote_port"):
        v = getattr(args, name)
        if not 0 <= v <= 65535:
            return _error(f"--{name.replace('_', '-')} must be in [0, 65535], got {v}")
    if args.stats_json is not None:
        if args.stats_json.is_dir():
            return _error(f"--stats-json: {args.stats_json} is a directory")
        parent = args.stats_json.parent
        if not parent.is_dir():
            return _error(f"--stats-json: no such directory {parent}")
    if not args.connection:
        try:
            socket.getaddrinfo(args.remote_host, args.remote_port, socket.AF_INET, socket.SOCK_DGRAM)
        except (OSError, UnicodeError) as exc:
            return _error(f"--remote-host: cannot resolve {args.remote_host}: {exc}")
    live = None
    if args.live is not None:
        from ucfas_mav.log.live import LiveViewError, check_live_available, parse_live_address

        if args.record is None:
            return _error("--live serves what the recording writes: add --record [DIR]")
        try:
            live = parse_live_address(args.live)
            check_live_available(live)
        except LiveViewError as exc:
            return _error(str(exc))
    if not _version_ok(args.autopilot_version):
        return _error(f"--autopilot-version {args.autopilot_version!r}: expected X.Y.Z[-rcN|-betaN|-dev]")
    overrides: list[tuple[str, float]] = []
    for item in args.param:
        name, sep, text = item.partition("=")
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not sep or not name or not math.isfinite(value):
            return _error(f"--param {item!r}: expected NAME=VALUE with a finite number")
        overrides.append((name.strip(), value))
    from sim_vehicle.link_impairment import ImpairmentError, impairment_from_options

    try:
        impairment = impairment_from_options(
            args.link_latency_ms,
            args.link_jitter_ms,
            args.link_loss,
            args.link_duplicate,
            args.link_reorder,
            args.link_seed,
        )
    except ImpairmentError as exc:
        return _error(str(exc))
    key = None
    if args.signing_key is not None:
        try:
            key = load_signing_key(str(args.signing_key))
        except ValueError as exc:
            return _error(str(exc))

    try:
        if args.connection:
            transport: UdpTransport | PymavlinkTransport = PymavlinkTransport(args.connection)
        else:
            transport = UdpTransport(args.bind_host, args.bind_port, args.remote_host, args.remote_port)
    except (OSError, ValueError) as exc:
        where = args.connection or f"udp {args.bind_host}:{args.bind_port}"
        return _error(f"cannot open {where}: {exc}")
    if impairment.active:
        transport = ImpairedTransport(transport, impairment)  # type: ignore[assignment]

    counters = LinkCounters()
    recording = None
    tap = None
    if args.record is not None:
        from sim_vehicle.recording import RecordingError, VehicleRecording

        try:
            recording = VehicleRecording.open(args.record, config, args, sys.argv, live=live)
        except RecordingError as exc:
            transport.close()
            return _error(str(exc))
        tap = recording.tap
    endpoint = MavEndpoint(transport, counters, signing_key=key, protected_ids=PROTECTED_IDS, tap=tap)
    log = None if args.quiet else (lambda s: print(s, file=sys.stderr, flush=True))
    options = ServerOptions(
        lockstep=args.lockstep,
        lockstep_timeout_s=args.lockstep_timeout,
        profile=Profile(args.autopilot),
        physics_rate_hz=args.physics_rate,
        quiet=args.quiet,
        rate_loop=args.rate_loop,
        autopilot_version=args.autopilot_version,
        bundled_identity=args.identity == "bundled",
        param_overrides=tuple(overrides),
    )
    try:
        server = VehicleServer(config, endpoint, options, log=log)
    except ValueError as exc:
        transport.close()
        return _error(str(exc))

    def _stop(_signum: int, _frame: object) -> None:
        server.stop_requested = True

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    print(f"sim-vehicle: listening on {transport.describe()}", flush=True)
    if not args.quiet:
        mode = "lockstep" if args.lockstep else "real time"
        print(
            f"sim-vehicle: {args.autopilot} profile, {mode}, physics {server.physics_rate_hz:g} Hz"
            + (", signing on" if key else "")
            + (", lossy link" if impairment.active else "")
            + (f", recording to {recording.path}" if recording else "")
            + (f", live view on {live.url}" if live is not None else ""),
            file=sys.stderr,
            flush=True,
        )
    code = 0
    try:
        server.run()
    except Exception as exc:  # a bug, not input: say so, but still write the statistics
        code = 1
        server.stats.exit_reason = f"internal error: {type(exc).__name__}: {exc}"
        traceback.print_exc()
        print(f"error: sim-vehicle stopped by an internal error: {exc}", file=sys.stderr, flush=True)
    except BaseException as exc:
        server.stats.exit_reason = f"stopped by {type(exc).__name__}"
        raise
    finally:
        stats = server.stats
        try:
            stats = server.finish(None)
        finally:
            if recording is not None:
                with contextlib.suppress(Exception):
                    summary = recording.close(stats)
                    if summary.live is not None and not args.quiet:
                        print(f"sim-vehicle: {summary.live.describe()}", file=sys.stderr, flush=True)
            with contextlib.suppress(OSError):
                endpoint.close()
            if args.stats_json is not None:
                try:
                    args.stats_json.write_text(json.dumps(stats.as_dict(), indent=2, sort_keys=True) + "\n")
                except OSError as exc:
                    print(f"error: cannot write --stats-json {args.stats_json}: {exc.strerror or exc}",
                          file=sys.stderr, flush=True)
                    code = code or 1
    if code:
        return code
    if not args.quiet:
        c = stats.link
        print(
            f"sim-vehicle: stopped at t={stats.sim_time_s:.3f} s; malformed {c.malformed}, truncated "
            f"{c.truncated}, bad crc {c.bad_crc}, unknown {c.unknown}, non-finite {c.non_finite_refused}, "
            f"clamped {c.clamped}, wrong target {c.wrong_target}, unsigned {c.unsigned_refused}, "
            f"bad signature {c.bad_signature_refused}",
            file=sys.stderr,
            flush=True,
        )
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
