"""Run every ``benchmarks/bench_*.py`` once, one after another, and print their figures.

Each script prints a human summary and one JSON object on a line of its own; this runner
collects the JSON objects, adds the machine they came from, and prints (or writes, with
``--out FILE``) one JSON document. The README quotes its output.

    python benchmarks/run_all.py [--out results.json] [--only NAME ...]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def machine() -> dict[str, object]:
    """CPU model, core count, memory, Python and OS of this machine."""
    model = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem_gib = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem_gib = round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "memory_gib": mem_gib,
        "python": platform.python_version(),
        "os": platform.platform(),
    }


def last_json(text: str) -> dict[str, object] | None:
    for line in reversed(text.splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                continue
    return None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="also write the JSON document here")
    parser.add_argument("--only", nargs="*", help="bench names (e.g. controller bridge)")
    args = parser.parse_args()
    scripts = sorted(HERE.glob("bench_*.py"))
    if args.only:
        scripts = [s for s in scripts if s.stem.removeprefix("bench_") in args.only]
    results: dict[str, object] = {"machine": machine(), "date": time.strftime("%Y-%m-%d"), "benchmarks": {}}
    failed = 0
    for script in scripts:
        name = script.stem.removeprefix("bench_")
        print(f"== {name}", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, check=False)
        sys.stderr.write(proc.stdout)
        data = last_json(proc.stdout)
        if proc.returncode != 0 or data is None:
            failed += 1
            sys.stderr.write(proc.stderr[-2000:])
            data = {"error": f"exit {proc.returncode}", "stderr_tail": proc.stderr[-400:]}
        data["wall_s"] = round(time.perf_counter() - t0, 1)
        results["benchmarks"][name] = data  # type: ignore[index]
    text = json.dumps(results, indent=2)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
