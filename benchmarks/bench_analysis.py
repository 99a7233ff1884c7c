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

from support.synthetic_log import SynthSpec, write_synthetic_log  # noqa: E402

from ucfas_mav.analysis.run import analyze  # noqa: E402

FLOOR_MSG_PER_S = 50_000.0
#: messages the synthetic run writes per control step (frames raw + decoded, step, Foxglove)
MESSAGES_PER_STEP = 7.43


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=200_000, help="approximate log size [messages]")
    ap.add_argument("--runs", type=int, default=5, help="timed analyze() runs (median reported)")
    ap.add_argument("--log", type=Path, help="analyse this log instead of building one")
    args = ap.parse_args(argv)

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


if __name__ == "__main__":
    sys.exit(main())
