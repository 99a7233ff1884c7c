"""Analysis throughput: ``ucfas_mav.analysis.run.analyze`` on a synthetic log recorded by the real
recorder (the scripted run of ``tests/test_analysis_synth.py``, stretched to about
``--messages`` messages). Floor: 50,000 messages per second.

Prints one JSON object (median of ``--runs`` runs; wall time, and CPU time of this process,
which a loaded machine inflates less) and a human line.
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
sys.path.insert(0, str(REPO / "tests"))

from test_analysis_synth import SynthSpec, write_synthetic_log  # noqa: E402

from ucfas_mav.analysis.run import analyze  # noqa: E402

FLOOR_MSG_PER_S = 50_000.0
FLOOR_REPORT_S = 10.0
#: messages the synthetic run writes per control step (frames raw + decoded, step, Foxglove)
MESSAGES_PER_STEP = 7.43


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=200_000, help="approximate log size [messages]")
    ap.add_argument("--runs", type=int, default=5, help="timed analyze() runs (median reported)")
    ap.add_argument("--log", type=Path, help="analyse this log instead of building one")
    ap.add_argument("--report", action="store_true", help="time the full report of a 100 s flight")
    args = ap.parse_args(argv)
    if args.report:
        return report(args)

    with tempfile.TemporaryDirectory(prefix="bench_analysis_") as tmp:
        build_s = 0.0
        if args.log is None:
            steps = max(2000, round(args.messages / MESSAGES_PER_STEP))
            track_s = steps / 250.0 - 6.0
            spec = SynthSpec(track_s=track_s, missed=(), near_miss=())
            path = Path(tmp) / "bench.mcap"
            t0 = time.perf_counter()
            write_synthetic_log(path, spec)
            build_s = time.perf_counter() - t0
        else:
            path = args.log
        analyze(path)  # warm-up (imports, page cache)
        times = []
        cpu = []
        result = None
        for _ in range(max(1, args.runs)):
            t0 = time.perf_counter()
            c0 = time.process_time()
            result = analyze(path)
            cpu.append(time.process_time() - c0)
            times.append(time.perf_counter() - t0)
        assert result is not None
        median_s = statistics.median(times)
        rate = result.messages / median_s
        out = {
            "benchmark": "analysis",
            "messages": result.messages,
            "steps": result.steps,
            "file_bytes": path.stat().st_size,
            "build_s": round(build_s, 3),
            "runs": len(times),
            "median_s": median_s,
            "min_s": min(times),
            "messages_per_s": rate,
            "cpu_median_s": statistics.median(cpu),
            "messages_per_cpu_s": result.messages / statistics.median(cpu),
            "steps_per_s": result.steps / median_s,
            "floor_messages_per_s": FLOOR_MSG_PER_S,
            "ratio_to_floor": rate / FLOOR_MSG_PER_S,
            "meets_floor": rate >= FLOOR_MSG_PER_S,
        }
    print(json.dumps(out))
    print(f"analysis: {result.messages} messages in {median_s:.3f} s (median of {len(times)}): "
          f"{rate:,.0f} msg/s, {rate / FLOOR_MSG_PER_S:.1f}x the 50,000 msg/s floor "
          f"({out['messages_per_cpu_s']:,.0f} msg per CPU second)")
    return 0 if out["meets_floor"] else 1


def _fly_100s(logs: Path) -> Path:
    import subprocess

    res = subprocess.run([sys.executable, "-m", "ucfas_mav", "fly", "--duration", "100", "--logs", str(logs),
                          "--json", "--quiet"], capture_output=True, text=True, cwd=REPO, timeout=600)
    if res.returncode != 0:
        raise SystemExit(f"fly failed: {res.stderr[-2000:]}")
    log = Path(json.loads(res.stdout)["log"])
    return log if log.is_absolute() else REPO / log


def report(args: argparse.Namespace) -> int:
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
