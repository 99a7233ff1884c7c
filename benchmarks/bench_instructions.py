"""The controller step and the log analysis in CPU instructions, counted by valgrind's callgrind.

Seconds on a shared machine drift by more than the few per cent a refactor moves; an
instruction count of the same interpreter doing the same work does not (callgrind counts
instructions, not time: it repeats whatever else the machine is doing). The script runs a
child Python under ``valgrind --tool=callgrind`` twice, once with ``--short`` and once with
``--long`` repetitions, and reports the difference divided by the difference in
repetitions, so start-up and imports cancel. The children run with ``PYTHONHASHSEED=0``
(unless set); counts still move by 1 to 3 % from run to run here, so compare medians of a
few runs:

* ``--subject controller``: ``UCFASController.compute`` calls on the same 512 (state,
  reference) pairs (a helix with a yaw wave and a small error; the plain law, no guard, no
  saturation); instructions per call.
* ``--subject observer``: the same with the disturbance observer (``ucfas-dob``; each wrap
  of the 512 pairs steps time back, so one call in 512 restarts the observer).
* ``--subject rates-px4`` / ``rates-arducopter``: the rates-thrust path's rate-loop inversion,
  ``RateSetpointInverter.rates`` / ``ArduCopterSetpointInverter.rates`` for the bundled
  vehicle's default loop (1000 Hz, the autopilot's default gains), one call a 4 ms period
  (250 Hz) on a smooth rate wave and the torque that flies it (the inputs repeat every 512
  calls; the vehicle clock runs on, so every call re-synchronises the model as in flight),
  the setpoint arriving ``--delay-ms`` after the measurement (default 0: the bundled
  vehicle without link latency); instructions per call. The child prints the sum of the
  setpoints in full precision: equal between versions that compute the same numbers.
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
import math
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

CHILD_RATES = r"""
import math, sys
from sim_vehicle import rate_control as rc
from sim_vehicle.config import VehicleConfig
from ucfas_mav.mavlink.rate_inversion import RateLoopModel, RateSetpointInverter

n, autopilot, delay_s = int(sys.argv[1]), sys.argv[2], float(sys.argv[3]) * 1e-3
cfg = VehicleConfig()
jx, jy, jz = cfg.inertia_kgm2
fs, period, lim = cfg.physics_rate_hz, 0.004, (4.0 * math.pi,) * 3
if autopilot == "px4":
    prm = dict(rc.Px4RateParams().as_params())
    rotors = rc.quad_x_rotors(cfg.arm_length_m, cfg.rotor_thrust_max_n, cfg.yaw_moment_ratio_m)
    for i, r in enumerate(rotors):
        prm |= {f"CA_ROTOR{i}_PX": r.px_m, f"CA_ROTOR{i}_PY": r.py_m, f"CA_ROTOR{i}_KM": r.km_m,
                f"CA_ROTOR{i}_CT": r.ct_n}
    model = RateLoopModel.from_px4_params(prm, loop_rate_hz=fs, weight_n=cfg.weight_n,
                                          hover_thrust=cfg.hover_throttle)
    inv = RateSetpointInverter(model, cfg.inertia_kgm2, lim)
else:
    from ucfas_mav.mavlink.arducopter_rate_inversion import (
        ArduCopterLoopModel, ArduCopterSetpointInverter, quad_x_torque_per_unit)
    scale = quad_x_torque_per_unit(cfg.arm_length_m, cfg.yaw_moment_ratio_m,
                                   cfg.weight_n / (4.0 * cfg.hover_throttle))
    model = ArduCopterLoopModel.from_params(rc.ArduCopterRateParams().as_params(), loop_rate_hz=fs,
                                            torque_per_unit_nm=scale)
    inv = ArduCopterSetpointInverter(model, cfg.inertia_kgm2, lim)
# One wave period is 512 calls: w = A sin(2 pi f t + phi) per axis, the torque J w' + w x J w.
f = 1.0 / (512 * period)
amp, phase = (1.2, 0.8, 0.5), (0.0, 1.0, 2.0)
inputs = []
for k in range(512):
    t = k * period
    p, q, r = (a * math.sin(2 * math.pi * f * t + ph) for a, ph in zip(amp, phase))
    dp, dq, dr = (2 * math.pi * f * a * math.cos(2 * math.pi * f * t + ph) for a, ph in zip(amp, phase))
    inputs.append(((p, q, r), (jx * dp + (jz - jy) * q * r, jy * dq + (jx - jz) * p * r,
                               jz * dr + (jy - jx) * p * q)))
total = 0.0
for i in range(n):
    w, tau = inputs[i % 512]
    total += sum(inv.rates(w, tau, period, False, i * period, delay_s))
print("setpoint_sum", repr(total))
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
          observer: bool = False, rates: tuple[str, float] | None = None) -> tuple[int, str]:
    """Instructions callgrind counts for a child that repeats its work ``calls`` times; its stdout.

    ``rates``: the rate-inversion child, (autopilot, delay [ms]).
    """
    child = workdir / "child.py"
    child.write_text(CHILD_RATES if rates is not None else CHILD if log is None else CHILD_ANALYSIS)
    extra = [] if rates is None else [rates[0], repr(rates[1])]
    out = workdir / f"callgrind.{calls}.out"
    env = dict(os.environ)
    env.setdefault("PYTHONHASHSEED", "0")  # the same dict and set layouts in every child
    if source is not None:
        env["PYTHONPATH"] = str(source) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run(
        ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", sys.executable, str(child),
         str(calls), *([str(log.resolve())] if log is not None else []), *(["observer"] if observer else []),
         *extra],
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
    ap.add_argument("--subject", default="controller",
                    choices=("controller", "observer", "rates-px4", "rates-arducopter", "analysis"))
    ap.add_argument("--delay-ms", type=float, default=0.0,
                    help="setpoint delay for the rates-* subjects [ms] (default 0)")
    ap.add_argument("--log", type=Path, default=None, help="the log to analyse (--subject analysis)")
    ap.add_argument("--short", type=int, default=None,
                    help="repetitions in the first run (2000 calls; 200 rates-*; 1 analysis)")
    ap.add_argument("--long", type=int, default=None,
                    help="repetitions in the second run (12000 calls; 1200 rates-*; 3)")
    ap.add_argument("--source", type=Path, default=None, help="checkout whose ucfas_mav to measure")
    args = ap.parse_args(argv)
    analysis = args.subject == "analysis"
    if analysis and (args.log is None or not args.log.is_file()):
        ap.error("--subject analysis needs --log FILE.mcap (an existing log)")
    rates = None
    if args.subject.startswith("rates-"):
        if not (math.isfinite(args.delay_ms) and 0.0 <= args.delay_ms <= 1000.0):
            ap.error(f"--delay-ms must be in [0, 1000], got {args.delay_ms:g}")
        rates = (args.subject.removeprefix("rates-"), args.delay_ms)
    short_n = args.short if args.short is not None else (1 if analysis else 200 if rates else 2_000)
    long_n = args.long if args.long is not None else (3 if analysis else 1_200 if rates else 12_000)
    if shutil.which("valgrind") is None:
        print("valgrind not found on PATH", file=sys.stderr)
        return 2
    if long_n <= short_n:
        ap.error("--long must exceed --short")
    with tempfile.TemporaryDirectory() as tmp:
        observer = args.subject == "observer"
        log = args.log if analysis else None
        short, _ = count(short_n, args.source, Path(tmp), log, observer, rates)
        long, text = count(long_n, args.source, Path(tmp), log, observer, rates)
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
    elif rates is not None:
        m = re.search(r"setpoint_sum (\S+)", text)
        out.update(instructions_per_call=per_rep, delay_ms=rates[1], setpoint_sum=m.group(1) if m else None)
        print(f"{args.subject} inverter rates(): {per_rep:,.0f} instructions per call "
              f"(delay {rates[1]:g} ms; {source})")
    else:
        out["instructions_per_call"] = per_rep
        what = "UC-FAS with the disturbance observer" if args.subject == "observer" else "UC-FAS"
        print(f"{what} compute: {per_rep:,.0f} instructions per call ({source})")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
