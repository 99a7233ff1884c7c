"""``ucfas-mav analyze LOG [LOG ...]``: metrics, plots and an HTML report of recorded runs.

One log: a summary table on stdout (``--json``: one JSON object), PNGs and
``report.html`` in ``<log stem>_report/`` next to the log (or ``--out DIR``). Several
logs: the runs side by side (``--json``: a list of objects), one report per run and a
comparison plot and page (``comparison.png``, ``comparison.html``) in ``--out DIR``
(default ``comparison_report/`` next to the first log), each run's report in
``DIR/<stem>_report/``.

``--vehicle-log FILE`` (one log): the autopilot's own log of the same flight (PX4 ULog,
ArduPilot DataFlash, a MAVLink tlog, the bundled vehicle's ``sim-vehicle --record`` MCAP or a
``log import`` of any) joined with the bridge's record (:mod:`ucfas_mav.analysis.vehicle_report`):
``vehicle_log.png`` and ``vehicle_log.json`` in the report directory, a few lines on stdout,
the key ``vehicle_log`` in ``--json``.

An autopilot log (``.ulg``, ``.bin``, ``.tlog``, or its ``log import`` MCAP) as the LOG: its own
report (:mod:`ucfas_mav.analysis.autopilot_report`): modes and arming, attitude and rate
setpoints against the estimate, position and velocity, actuator outputs, message rates.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path
from typing import TextIO

from ucfas_mav.core.metrics import DEFAULT_SETTLE_S


class ProgressLine:
    """A single updating progress line ("\\r"-rewritten) on a stream (stderr)."""

    def __init__(self, name: str, stream: TextIO | None = None) -> None:
        self.name = name
        self.stream = stream if stream is not None else sys.stderr
        self.t0 = time.perf_counter()
        self._width = 0
        self._shown = False

    def __call__(self, fraction: float, messages: int) -> None:
        elapsed = time.perf_counter() - self.t0
        rate = messages / elapsed if elapsed > 0 else 0.0
        text = f"analyze {self.name}: {100.0 * fraction:5.1f} %  {messages} messages  {rate:,.0f} msg/s"
        pad = " " * max(0, self._width - len(text))
        self._width = len(text)
        self.stream.write("\r" + text + pad)
        self.stream.flush()
        self._shown = True

    def close(self) -> None:
        if self._shown:
            self.stream.write("\n")
            self.stream.flush()
            self._shown = False


def _settle(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value >= 0.0):
        raise argparse.ArgumentTypeError(f"must be finite and >= 0, got {text!r}")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``analyze`` sub-command."""
    p = subparsers.add_parser(
        "analyze",
        help="metrics, plots and an HTML report of recorded runs (MCAP logs)",
        description=(
            "Analyse recorded runs: tracking error per axis and 3-D (RMS and max over the tracking "
            "phase after --settle seconds), yaw error, saturation time, control effort, loop timing "
            "(latency percentiles, jitter, missed periods), message loss from MAVLink sequence "
            "numbers, the vehicle's mode and arming timeline. Writes PNG plots and a self-contained "
            "HTML report. Two or more logs are compared side by side. An autopilot log (PX4 ULog, ArduPilot "
            "DataFlash, MAVLink tlog, or its log import) gets its own report: modes and arming, attitude "
            "and rate setpoints against the estimate, position, velocity, actuator outputs, message rates."
        ),
    )
    p.add_argument("logs", nargs="+", type=Path, metavar="LOG",
                   help="MCAP log(s) written by the recorder; or one autopilot log (.ulg, .bin, .tlog, "
                        "or its log import MCAP) for a report of what the autopilot logged")
    p.add_argument("--settle", type=_settle, default=DEFAULT_SETTLE_S, metavar="S",
                   help=f"seconds of the tracking phase excluded from the error statistics "
                        f"(default {DEFAULT_SETTLE_S:g})")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="report directory (default: <log stem>_report/ next to the log; several logs: "
                        "comparison_report/ next to the first)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON (a list for several logs)")
    p.add_argument("--no-plots", action="store_true", help="write no PNGs (the HTML report has tables only)")
    p.add_argument("--vehicle-log", type=Path, metavar="FILE",
                   help="the autopilot's own log of the same flight (.ulg, .bin, .tlog, or the MCAP of "
                        "sim-vehicle --record or log import): what the autopilot did with each body-rate "
                        "setpoint sent (one LOG only)")
    p.add_argument("--progress", action="store_true",
                   help="show a progress line on stderr (default: only when stderr is a terminal)")
    p.set_defaults(func=run)


def _error(text: str) -> int:
    print(f"error: {text}", file=sys.stderr)
    return 1


def _autopilot_log(path: Path) -> bool:
    """An autopilot log itself (.ulg, .bin, .tlog) or its ``log import``."""
    if path.suffix.lower() in {s for suffixes in _import_formats().values() for s in suffixes}:
        return path.is_file()
    from ucfas_mav.analysis.autopilot_report import is_autopilot_import

    return path.suffix.lower() == ".mcap" and path.is_file() and is_autopilot_import(path)


def _import_formats() -> dict[str, tuple[str, ...]]:
    from ucfas_mav.log.vehicle_import import FORMATS

    return FORMATS


def _run_autopilot(args: argparse.Namespace, path: Path) -> int:
    """``analyze`` of an autopilot log: imported first (into a temporary file) if not MCAP."""
    import tempfile

    from ucfas_mav.analysis.autopilot_report import analyze_autopilot, write_autopilot_report
    from ucfas_mav.analysis.report import default_report_dir
    from ucfas_mav.log.reader import LogError
    from ucfas_mav.log.vehicle_import import VehicleLogError, import_log

    out = args.out if args.out is not None else default_report_dir(path)
    with tempfile.TemporaryDirectory(prefix="ucfas-analyze-") as tmp:
        mcap = path
        try:
            if path.suffix.lower() != ".mcap":
                mcap = import_log(path, Path(tmp) / f"{path.stem}.mcap").output
            analysis = analyze_autopilot(mcap)
        except (LogError, VehicleLogError) as exc:
            return _error(str(exc))
        try:
            html = write_autopilot_report(analysis, out, plots=not args.no_plots)
        except OSError as exc:
            return _error(f"cannot write the report: {exc.strerror or exc}"
                          + (f": {exc.filename}" if getattr(exc, "filename", None) else ""))
    try:
        if args.json:
            print(json.dumps(analysis.to_dict(), indent=1, allow_nan=False))
            print(f"report: {html}", file=sys.stderr)
        else:
            print(analysis.describe())
            print(f"report: {html}")
        sys.stdout.flush()
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    return 0


def run(args: argparse.Namespace) -> int:
    """Run ``ucfas-mav analyze``; returns the exit code (0 ok, 1 a bad log or unwritable output)."""
    from ucfas_mav.analysis.report import default_report_dir, summary_table, write_comparison, write_report
    from ucfas_mav.analysis.run import LogError, analyze

    logs: list[Path] = list(args.logs)
    vehicle_log: Path | None = getattr(args, "vehicle_log", None)
    if vehicle_log is not None and len(logs) != 1:
        return _error("--vehicle-log joins one flight: give exactly one LOG")
    if vehicle_log is not None and not vehicle_log.is_file():
        return _error(f"{vehicle_log}: no such file")
    autopilot = [p for p in logs if _autopilot_log(p)]
    if autopilot:
        if len(logs) != 1 or vehicle_log is not None:
            return _error(f"{autopilot[0]}: an autopilot log is analysed on its own (one LOG, no "
                          "--vehicle-log; to join it with the bridge's log: "
                          "analyze BRIDGE.mcap --vehicle-log FILE)")
        return _run_autopilot(args, logs[0])
    show_progress = bool(args.progress) or sys.stderr.isatty()
    analyses = []
    for path in logs:
        progress = ProgressLine(path.name) if show_progress else None
        try:
            analyses.append(analyze(path, settle_s=args.settle, progress=progress))
        except LogError as exc:
            return _error(str(exc))
        finally:
            if progress is not None:
                progress.close()

    joined = None
    if vehicle_log is not None:
        from ucfas_mav.analysis.vehicle_log import VehicleLogReadError
        from ucfas_mav.analysis.vehicle_report import join_vehicle_log

        try:
            joined = join_vehicle_log(analyses[0], vehicle_log)
        except VehicleLogReadError as exc:
            return _error(str(exc))

    notes: list[str] = []
    try:
        if len(analyses) == 1:
            out = args.out if args.out is not None else default_report_dir(analyses[0].path)
            files = write_report(analyses[0], out, plots=not args.no_plots)
            notes.append(f"report: {files.html}")
            if joined is not None:
                from ucfas_mav.analysis.vehicle_report import write_vehicle_join

                for written in write_vehicle_join(joined, out, plots=not args.no_plots):
                    notes.append(f"vehicle log: {written}")
        else:
            out = args.out if args.out is not None else logs[0].with_name("comparison_report")
            stems = [a.path.stem for a in analyses]
            for i, a in enumerate(analyses):
                unique = stems.count(a.path.stem) == 1
                name = f"{a.path.stem}_report" if unique else f"{i}_{a.path.stem}_report"
                files = write_report(a, out / name, plots=not args.no_plots)
                notes.append(f"report: {files.html}")
            files = write_comparison(analyses, out, plots=not args.no_plots)
            notes.append(f"comparison: {files.html}")
    except OSError as exc:
        return _error(f"cannot write the report: {exc.strerror or exc}"
                      + (f": {exc.filename}" if getattr(exc, "filename", None) else ""))

    try:
        if args.json:
            dicts = [a.to_dict() for a in analyses]
            if joined is not None:
                dicts[0]["vehicle_log"] = joined.to_dict()
            print(json.dumps(dicts[0] if len(dicts) == 1 else dicts, indent=1, allow_nan=False))
            for note in notes:
                print(note, file=sys.stderr)
        else:
            print(summary_table(analyses))
            if joined is not None:
                print(joined.describe())
            for note in notes:
                print(note)
        sys.stdout.flush()
    except BrokenPipeError:  # e.g. piped into `head`: the reader left, nothing to report
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    return 0
