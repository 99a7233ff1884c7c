"""``ucfas-mav replay LOG --verify`` and ``ucfas-mav replay LOG --to URL [--speed X]``.

* ``--verify``: rebuild the recorded controller from the log's metadata, feed it the
  recorded states and references, compare every command bit for bit. Prints
  ``N steps, bit-identical`` (exit 0) or the first divergence (step, field, recorded,
  replayed; exit 1).
* ``--to URL``: re-send the recorded vehicle-side frames byte-exact over MAVLink (any
  pymavlink connection string, e.g. ``udpout:127.0.0.1:14550``) with the recorded timing
  (log time: flight speed, also for a lockstep log) divided by ``--speed`` (default 1).

Both need a finished log (``ucfas-mav log recover`` repairs a killed recording).
Errors: one ``error: ...`` line on stderr, exit 1, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ucfas_mav.commands.log import positive_number
from ucfas_mav.log.format import Direction
from ucfas_mav.log.reader import LogError, open_log

EXIT_OK = 0
EXIT_FAIL = 1


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "replay",
        help="verify a log's commands bit for bit, or re-send its vehicle stream",
        description="Replay a recorded log: --verify re-runs the recorded controller on the recorded "
        "states and compares every command bit for bit; --to URL re-sends the recorded vehicle-side "
        "MAVLink frames with their timing.",
    )
    p.add_argument("log", type=Path, help="MCAP log file")
    mode = p.add_mutually_exclusive_group(required=True)
    mode.add_argument("--verify", action="store_true", help="re-run the controller, compare every command")
    mode.add_argument(
        "--to", metavar="URL", help="re-send the vehicle-side frames to this MAVLink connection"
    )
    p.add_argument(
        "--speed",
        type=positive_number,
        default=1.0,
        metavar="X",
        help="time scale for --to, relative to flight speed (2 = twice as fast)",
    )
    p.add_argument(
        "--direction",
        choices=("rx", "tx"),
        help="frames to re-send (default: the vehicle's: rx in a bridge log, tx in a sim-vehicle log)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ucfas_mav.log.replay import ReplayError

    try:
        if args.verify:
            return _verify(args)
        return _resend(args)
    except (LogError, ReplayError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAIL
    except OSError as exc:
        print(f"error: {args.log}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_FAIL
    except Exception as exc:  # a corrupt log must never show a traceback
        print(f"error: {args.log}: cannot replay ({type(exc).__name__}: {exc})", file=sys.stderr)
        return EXIT_FAIL


def _verify(args: argparse.Namespace) -> int:
    from ucfas_mav.log.replay import verify_log

    with open_log(args.log, allow_unfinished=False) as log:
        result = verify_log(log)
    print(result.describe())
    if result.divergence is not None:
        return EXIT_FAIL
    if result.compared == 0:
        print(f"error: {args.log}: no controller steps to verify", file=sys.stderr)
        return EXIT_FAIL
    return EXIT_OK


def _resend(args: argparse.Namespace) -> int:
    from ucfas_mav.log.replay import resend_log

    def progress(n: int) -> None:
        if not args.quiet:
            print(f"\rsent {n} frames", end="", file=sys.stderr, flush=True)

    with open_log(args.log, allow_unfinished=False) as log:
        direction = Direction(args.direction) if args.direction else None
        result = resend_log(log, args.to, speed=args.speed, direction=direction, progress=progress)
    if not args.quiet:
        print("\r", end="", file=sys.stderr)
    print(result.describe())
    if result.frames == 0:
        print(f"error: {args.log}: no {result.direction.value} frames to send", file=sys.stderr)
        return EXIT_FAIL
    return EXIT_OK
