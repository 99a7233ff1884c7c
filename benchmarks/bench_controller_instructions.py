"""UC-FAS controller step in CPU instructions per call, counted by valgrind's callgrind.

Seconds on a shared machine drift by more than the few per cent a refactor moves; an
instruction count of the same interpreter running the same calls does not (callgrind counts
instructions, not time: it repeats whatever else the machine is doing). The script runs a
child Python under ``valgrind --tool=callgrind`` twice, with ``--short`` and ``--long``
``UCFASController.compute`` calls on the same 512 (state, reference) pairs (a helix with a
yaw wave and a small error; the plain law, no guard, no saturation), and reports the
difference divided by the difference in calls, so start-up and imports cancel.

``--source DIR`` measures the ``ucfas_mav`` of another checkout (e.g. an older commit in a
``git worktree``) with this interpreter: the child uses only the top-level API
(``UCFASController``, ``VehicleParams``, ``VehicleState``, ``ReferenceSample``), which every
version has. Needs valgrind on PATH. Prints a human line and one JSON object.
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


def count(calls: int, source: Path | None, workdir: Path) -> int:
    """Instructions callgrind counts for a child that makes ``calls`` controller calls."""
    child = workdir / "child.py"
    child.write_text(CHILD)
    out = workdir / f"callgrind.{calls}.out"
    env = dict(os.environ)
    if source is not None:
        env["PYTHONPATH"] = str(source) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run(
        ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable, str(child),
         str(calls)],
        capture_output=True, text=True, env=env, cwd=workdir, check=False,
    )
    if proc.returncode != 0:
        raise SystemExit(f"child failed ({proc.returncode}): {proc.stderr.strip()[-500:]}")
    m = re.search(r"Collected : (\d+)", proc.stderr)
    if m is None:
        raise SystemExit("callgrind printed no instruction count")
    return int(m.group(1))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--short", type=int, default=2_000, help="calls in the first run")
    ap.add_argument("--long", type=int, default=12_000, help="calls in the second run")
    ap.add_argument("--source", type=Path, default=None, help="checkout whose ucfas_mav to measure")
    args = ap.parse_args(argv)
    if shutil.which("valgrind") is None:
        print("valgrind not found on PATH", file=sys.stderr)
        return 2
    if args.long <= args.short:
        ap.error("--long must exceed --short")
    with tempfile.TemporaryDirectory() as tmp:
        short = count(args.short, args.source, Path(tmp))
        long = count(args.long, args.source, Path(tmp))
    per_call = (long - short) / (args.long - args.short)
    source = str(args.source) if args.source else "this checkout"
    print(f"UC-FAS compute: {per_call:,.0f} instructions per call ({source})")
    print(json.dumps({"instructions_per_call": per_call, "short": [args.short, short],
                      "long": [args.long, long], "source": source, "python": sys.version.split()[0]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
