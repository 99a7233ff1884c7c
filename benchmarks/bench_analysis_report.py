"""The whole ``ucfas-mav analyze`` of a 100 s flight: flies the paper's spiral on the bundled
vehicle (lockstep, recorded; or takes ``--log``), then times ``analyze`` + ``write_report``
(the PNGs, rendered in parallel processes, and the interactive HTML) end to end, median of
``--runs``. Floor: the report written in under 10 s.

Prints one JSON object (wall and CPU time, this process and its children, the 1-minute
load average: on a shared machine the wall time is noisy) and a human line.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

from ucfas_mav.analysis.run import analyze  # noqa: E402

FLOOR_REPORT_S = 10.0


def _fly_100s(logs: Path) -> Path:
    import subprocess

    res = subprocess.run([sys.executable, "-m", "ucfas_mav", "fly", "--duration", "100", "--logs", str(logs),
                          "--json", "--quiet"], capture_output=True, text=True, cwd=REPO, timeout=600)
    if res.returncode != 0:
        raise SystemExit(f"fly failed: {res.stderr[-2000:]}")
    log = Path(json.loads(res.stdout)["log"])
    return log if log.is_absolute() else REPO / log


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3, help="timed runs (median reported)")
    ap.add_argument("--log", type=Path, help="report this log instead of flying one")
    args = ap.parse_args(argv)
    import os

    from ucfas_mav.analysis.report import write_report

    with tempfile.TemporaryDirectory(prefix="bench_report_") as tmp:
        log = args.log if args.log is not None else _fly_100s(Path(tmp) / "logs")
        runs = max(1, min(args.runs, 3))
        times, cpu = [], []
        for i in range(runs):
            t0 = time.perf_counter()
            c0 = os.times()
            a = analyze(log)
            files = write_report(a, Path(tmp) / f"report{i}")
            c1 = os.times()
            times.append(time.perf_counter() - t0)
            cpu.append((c1.user - c0.user) + (c1.system - c0.system) + (c1.children_user - c0.children_user)
                       + (c1.children_system - c0.children_system))
        median_s = statistics.median(times)
        out = {
            "benchmark": "analysis_report",
            "log_messages": a.messages,
            "steps": a.steps,
            "flight_s": a.end_time_s,
            "runs": runs,
            "median_s": median_s,
            "min_s": min(times),
            "cpu_median_s": statistics.median(cpu),
            "html_bytes": files.html.stat().st_size,
            "pngs": len(files.images),
            "floor_s": FLOOR_REPORT_S,
            "ratio_to_floor": FLOOR_REPORT_S / median_s,
            "meets_floor": median_s < FLOOR_REPORT_S,
            "load_average_1min": os.getloadavg()[0],
        }
    print(json.dumps(out))
    print(f"analyze report of a {out['flight_s']:.0f} s flight ({a.steps} steps, {a.messages} messages): "
          f"{median_s:.2f} s wall (median of {runs}), {out['cpu_median_s']:.2f} s CPU; floor < 10 s; "
          f"load {out['load_average_1min']:.1f}")
    return 0 if out["meets_floor"] else 1



if __name__ == "__main__":
    sys.exit(main())
