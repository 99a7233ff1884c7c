"""Realistic-profile tracking floor: `fly --profile realistic`, spiral, thrust-torque, 250 Hz, over
real MAVLink in lockstep, true position RMS (ODOMETRY ground truth) after the 10 s settle, for
every controller on the same run set (seeds of the vehicle's wind and sensor streams).

Reports the median over seeds per controller (lockstep runs are deterministic: the machine's
load changes the wall time only). ``--evp-noise`` overrides the vehicle filter's EKF2_EVP_NOISE
(PX4 default 0.1 m; 0.01 m is its minimum, what motion-capture users set). ``--poles`` is
passed to every controller's ``fly --poles`` (e.g. ``velocity-filter=-10``: the bridge's
position-consistent velocity, :mod:`ucfas_mav.control.state_filter`).

    python benchmarks/bench_realistic_floor.py [--seeds 0 1 2] [--duration 40] [--evp-noise M]
        [--poles SPEC]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from sim_vehicle.config import VehicleConfig

CONTROLLERS = ("ucfas", "ucfas-integral", "ucfas-dob", "geometric", "cascade")


def _fly(profile: Path, controller: str, duration_s: float, poles: str | None) -> dict:
    cmd = [sys.executable, "-m", "ucfas_mav", "fly", "--profile", str(profile), "--controller", controller,
           "--duration", f"{duration_s:g}", "--json", "--quiet", "--no-record"]
    if poles:
        cmd += ["--poles", poles]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
    try:
        out = json.loads(r.stdout)
    except json.JSONDecodeError:
        out = {"ok": False, "message": r.stderr.strip()[-300:]}
    print(f"{profile.name} {controller}: ok={out.get('ok')} "
          f"true_position_rms_m={out.get('true_position_rms_m')} position_rms_m={out.get('position_rms_m')}",
          file=sys.stderr, flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--duration", type=float, default=40.0)
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS))
    ap.add_argument("--evp-noise", type=float, default=None)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--poles", default=None, help="fly --poles for every controller")
    args = ap.parse_args(argv)
    base = VehicleConfig.profile("realistic")
    if args.evp_noise is not None:
        base = base.with_(ekf2_evp_noise_m=args.evp_noise)
    with tempfile.TemporaryDirectory() as tmp:
        profiles = {}
        for seed in args.seeds:
            p = Path(tmp) / f"realistic_seed{seed}.toml"
            base.with_(seed=seed).save_toml(p)
            profiles[seed] = p
        jobs = [(c, s) for c in args.controllers for s in args.seeds]
        with ThreadPoolExecutor(max_workers=args.jobs) as ex:
            results = list(ex.map(lambda j: _fly(profiles[j[1]], j[0], args.duration, args.poles), jobs))
    table: dict[str, dict] = {}
    for (c, s), r in zip(jobs, results, strict=True):
        row = table.setdefault(c, {"runs": {}})
        row["runs"][s] = {"ok": r.get("ok"), "true_position_rms_m": r.get("true_position_rms_m"),
                          "position_rms_m": r.get("position_rms_m"), "message": r.get("message")}
    for row in table.values():
        vals = [v["true_position_rms_m"] for v in row["runs"].values()
                if v["true_position_rms_m"] is not None]
        row["median_true_position_rms_m"] = statistics.median(vals) if vals else None
    out = {"evp_noise_m": base.ekf2_evp_noise_m, "poles": args.poles, "duration_s": args.duration,
           "seeds": args.seeds, "controllers": table}
    print(json.dumps(out, indent=1))
    for c, row in table.items():
        m = row["median_true_position_rms_m"]
        mm = m * 1e3 if m is not None else float("nan")
        print(f"{c:16s} median true RMS {mm:8.2f} mm", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
