"""``ucfas-mav`` command line: one sub-command module per job in :mod:`ucfas_mav.commands`.

Each module in ``COMMANDS`` exposes ``register(subparsers) -> None``, which adds its
parser and sets ``func`` (``Callable[[argparse.Namespace], int]``) as the default.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from ucfas_mav import __version__

COMMANDS = ("simulate", "fly", "log", "replay", "analyze", "bench")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (all sub-commands)."""
    parser = argparse.ArgumentParser(
        prog="ucfas-mav",
        description="UC-FAS quadrotor tracking controller: simulate, fly over MAVLink, "
        "record to MCAP, replay and analyse.",
    )
    parser.add_argument("--version", action="version", version=f"ucfas-mav {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"ucfas_mav.commands.{name}")
        except ModuleNotFoundError as exc:  # during development a command may not exist yet
            if exc.name != f"ucfas_mav.commands.{name}":
                raise
            continue
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``ucfas-mav`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
