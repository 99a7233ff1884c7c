"""The controller step and the log analysis in CPU instructions, counted by valgrind's callgrind.

Seconds on a shared machine drift by more than the few per cent a refactor moves; an
instruction count of the same interpreter doing the same work does not (callgrind counts
instructions, not time: it repeats whatever else the machine is doing). The script runs a
child Python under ``valgrind --tool=callgrind`` twice, once with ``--short`` and once with
``--long`` repetitions, and reports the difference divided by the difference in
repetitions, so start-up and imports cancel:

* ``--subject controller``: ``UCFASController.compute`` calls on the same 512 (state,
  reference) pairs (a helix with a yaw wave and a small error; the plain law, no guard, no
  saturation); instructions per call.
* ``--subject observer``: the same with the disturbance observer (``ucfas-dob``; each wrap
  of the 512 pairs steps time back, so one call in 512 restarts the observer).
* ``--subject analysis --log FILE.mcap``: whole ``analyze(FILE)`` runs (defaults 1 and 3);
  instructions per analysis and per log message. Compare versions on the same file (a
  log every version reads, e.g. one written by the oldest).

``--source DIR`` measures the ``ucfas_mav`` of another checkout (e.g. an older commit in a
``git worktree``) with this interpreter: the children use only API every version has (the
top-level controller types; ``analyze`` from ``ucfas_mav.analysis.run`` or, before the
layered package, ``ucfas_mav.analysis``). Needs valgrind on PATH. Prints a human line and
one JSON object.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

CHILD = r"""
import math, sys
from ucfas_mav import ReferenceSample, UCFASController, VehicleParams, VehicleState

def ref(t):
    w = 0.5
    c, s = math.cos(w * t), math.sin(w * t)
    return ReferenceSample(
        t, (c, s, -1.5 - 0.1 * t), (-w * s, w * c, -0.1), (-w * w * c, -w * w * s, 0.0),
        (w**3 * s, -(w**3) * c, 0.0), (w**4 * c, w**4 * s, 0.0),
        0.3 * math.sin(0.4 * t), 0.12 * math.cos(0.4 * t), -0.048 * math.sin(0.4 * t))

n = int(sys.argv[1])
if sys.argv[2:] == ["observer"]:
    from ucfas_mav.control.observer import DisturbanceObserver
    ctrl = UCFASController(VehicleParams.paper(), observer=DisturbanceObserver())
else:
    ctrl = UCFASController(VehicleParams.paper())
pairs = []
for k in range(512):
    t = k * 0.004
    r = ref(t)
    e = 0.01 * math.sin(0.1 * k)
    s = VehicleState(t, tuple(p + e for p in r.position_ned_m), tuple(v - e for v in r.velocity_ned_mps),
                     (0.01 * e, -0.02 * e, r.yaw_rad + e), (0.1 * e, 0.05 * e, -0.02 * e))
    pairs.append((s, r))
    if int(ctrl.compute(s, r).limits) != 0:
        raise SystemExit("bench pairs left the unsaturated domain")
ctrl.reset()
for i in range(n):
    s, r = pairs[i % 512]
    ctrl.compute(s, r)
"""

CHILD_ANALYSIS = r"""
import sys
try:
    from ucfas_mav.analysis.run import analyze
except ImportError:  # the single-module layout before the layered package
    from ucfas_mav.analysis import analyze

n = int(sys.argv[1])
for _ in range(n):
    result = analyze(sys.argv[2])
print("messages", result.messages)
"""


def count(calls: int, source: Path | None, workdir: Path, log: Path | None = None,
          observer: bool = False) -> tuple[int, str]:
    """Instructions callgrind counts for a child that repeats its work ``calls`` times; its stdout."""
    child = workdir / "child.py"
    child.write_text(CHILD if log is None else CHILD_ANALYSIS)
    out = workdir / f"callgrind.{calls}.out"
    env = dict(os.environ)
    if source is not None:
        env["PYTHONPATH"] = str(source) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run(
        ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable, str(child),
         str(calls), *([str(log.resolve())] if log is not None else []), *(["observer"] if observer else [])],
        capture_output=True, text=True, env=env, cwd=workdir, check=False,
    )
    if proc.returncode != 0:
        raise SystemExit(f"child failed ({proc.returncode}): {proc.stderr.strip()[-500:]}")
    m = re.search(r"Collected : (\d+)", proc.stderr)
    if m is None:
        raise SystemExit("callgrind printed no instruction count")
    return int(m.group(1)), proc.stdout


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subject", choices=("controller", "observer", "analysis"), default="controller")
    ap.add_argument("--log", type=Path, default=None, help="the log to analyse (--subject analysis)")
    ap.add_argument("--short", type=int, default=None,
                    help="repetitions in the first run (2000 calls; 1 analysis)")
    ap.add_argument("--long", type=int, default=None, help="repetitions in the second run (12000 calls; 3)")
    ap.add_argument("--source", type=Path, default=None, help="checkout whose ucfas_mav to measure")
    args = ap.parse_args(argv)
    analysis = args.subject == "analysis"
    if analysis and (args.log is None or not args.log.is_file()):
        ap.error("--subject analysis needs --log FILE.mcap (an existing log)")
    short_n = args.short if args.short is not None else (1 if analysis else 2_000)
    long_n = args.long if args.long is not None else (3 if analysis else 12_000)
    if shutil.which("valgrind") is None:
        print("valgrind not found on PATH", file=sys.stderr)
        return 2
    if long_n <= short_n:
        ap.error("--long must exceed --short")
    with tempfile.TemporaryDirectory() as tmp:
        observer = args.subject == "observer"
        short, _ = count(short_n, args.source, Path(tmp), args.log if analysis else None, observer)
        long, text = count(long_n, args.source, Path(tmp), args.log if analysis else None, observer)
    per_rep = (long - short) / (long_n - short_n)
    source = str(args.source) if args.source else "this checkout"
    out: dict[str, object] = {"subject": args.subject, "short": [short_n, short], "long": [long_n, long],
                              "source": source, "python": sys.version.split()[0]}
    if analysis:
        m = re.search(r"messages (\d+)", text)
        messages = int(m.group(1)) if m else 0
        out.update(instructions_per_analysis=per_rep, messages=messages,
                   instructions_per_message=per_rep / messages if messages else None, log=str(args.log))
        print(f"analyze: {per_rep:,.0f} instructions per run, {per_rep / max(messages, 1):,.0f} per message "
              f"({messages:,} messages; {source})")
    else:
        out["instructions_per_call"] = per_rep
        what = "UC-FAS with the disturbance observer" if args.subject == "observer" else "UC-FAS"
        print(f"{what} compute: {per_rep:,.0f} instructions per call ({source})")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
