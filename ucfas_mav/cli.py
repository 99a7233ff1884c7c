"""``ucfas-mav`` command line: one sub-command module per job in :mod:`ucfas_mav.commands`.

Each module named in ``COMMANDS`` exposes ``register(subparsers) -> None``, which adds its
parser and sets ``func`` (``Callable[[argparse.Namespace], int]``) as the default.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from ucfas_mav import __version__
from ucfas_mav.core.errors import UcfasError

#: Sub-command name -> one-line help. Only the command that runs is imported, so
#: ``ucfas-mav log info`` does not pay for scipy, matplotlib or the controller.
COMMANDS: dict[str, str] = {
    "simulate": "fly a reference with UC-FAS on the in-process rigid body (the paper's experiment)",
    "fly": "fly a reference over MAVLink (default: the bundled vehicle, the paper's spiral)",
    "log": "inspect, validate, recover and export MCAP logs",
    "replay": "verify a log's commands bit for bit, or re-send its vehicle stream",
    "analyze": "metrics, plots and an HTML report of recorded runs (MCAP logs)",
    "bench": "compare UC-FAS with the baselines on every reference",
    "sweep": "run a sweep spec (grids, seeded draws) on a process pool or a Dask cluster",
}


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The argument parser; with ``only``, that sub-command is the one fully built."""
    parser = argparse.ArgumentParser(
        prog="ucfas-mav",
        description="UC-FAS quadrotor tracking controller: simulate, fly over MAVLink, "
        "record to MCAP, replay and analyse.",
    )
    parser.add_argument("--version", action="version", version=f"ucfas-mav {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in COMMANDS.items():
        if only is not None and name != only:
            sub.add_parser(name, help=help_text)
            continue
        module = importlib.import_module(f"ucfas_mav.commands.{name}")
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ucfas-mav`` console script."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    first = next((a for a in args_list if not a.startswith("-")), None)
    only = first if first in COMMANDS else None
    # Top-level help lists every command from COMMANDS without importing any of them.
    if only is None and not args_list:
        build_parser(only="").print_help()
        return 2
    parser = build_parser(only=only) if only is not None else build_parser(only="")
    args = parser.parse_args(args_list)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except UcfasError as exc:  # a command that did not map it itself: one line, no traceback
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:
        # Every command maps the failures it knows to clear messages; this is the net under
        # the ones nobody foresaw: one line, the traceback only on request.
        if os.environ.get("UCFAS_MAV_DEBUG"):
            raise
        print(
            f"error: unexpected failure ({type(exc).__name__}: {exc}); "
            "set UCFAS_MAV_DEBUG=1 for the traceback",
            file=sys.stderr,
        )
        return 1


if __name__ == "__main__":
    sys.exit(main())
