"""rates-thrust through the bundled vehicle's PX4 rate loop: tracking figures of ``ucfas-mav fly``.

Every run is the real command (vehicle subprocess, UDP, lockstep unless noted): the spiral,
PX4 profile, PX4's default rate gains (MC_*RATE_*, IMU_*_CUTOFF, MC_YAW_TQ_CUTOFF), body-rate
setpoints converted by the bridge for that PID loop. Reported per case: position RMS after
the settle time [m], max error [m], yaw RMS [rad], whether it flew to the end.

Floors: 250 Hz spiral RMS < 5 mm (aim 0.5 mm); with 10 ms link latency and 2 ms jitter each
way (the bundled vehicle's lossy link): flies to the end, RMS < 2 cm. Also reported, without a
floor: 100 Hz, the realistic profile (motor lag, drag, wind, noise) and thrust-torque on the
same vehicle for comparison. ``loadavg`` before and after (the machine is shared).

    python benchmarks/bench_rates_path.py            # 10 s of spiral per case
    python benchmarks/bench_rates_path.py --quick    # 4 s per case
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
FLOOR_RMS_M = 5e-3
AIM_RMS_M = 5e-4
FLOOR_LATENCY_RMS_M = 2e-2


def fly(*args: str, timeout: float = 600.0) -> dict:
    env = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}
    proc = subprocess.run(
        [sys.executable, "-m", "ucfas_mav", "fly", "--json", "--no-record", *args],
        capture_output=True, text=True, env=env, timeout=timeout, cwd=REPO,
    )
    try:
        res = json.loads(proc.stdout)
    except json.JSONDecodeError:
        res = {"ok": False, "message": proc.stderr.strip()[-300:]}
    res["exit_code"] = proc.returncode
    return res


def _has_flag(flag: str) -> bool:
    out = subprocess.run([sys.executable, "-m", "ucfas_mav", "fly", "--help"], capture_output=True, text=True,
                         cwd=REPO, env={**os.environ, "PYTHONPATH": str(REPO)}).stdout
    return flag in out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="4 s of spiral per case")
    args = ap.parse_args()
    dur = "4" if args.quick else "10"
    base = ("--duration", dur, "--settle", "2")
    cases: dict[str, tuple[str, ...]] = {
        "px4_rates_250hz": (*base, "--output-mode", "rates-thrust"),
        "px4_rates_100hz": (*base, "--output-mode", "rates-thrust", "--rate", "100"),
        "realistic_rates_250hz": (*base, "--output-mode", "rates-thrust", "--profile", "realistic"),
        "thrust_torque_250hz": (*base, "--output-mode", "thrust-torque"),
    }
    if _has_flag("--link-latency-ms"):
        cases["px4_rates_250hz_latency10ms_jitter2ms"] = (
            *base, "--output-mode", "rates-thrust", "--link-latency-ms", "10", "--link-jitter-ms", "2")
        cases["px4_rates_100hz_latency10ms_jitter2ms"] = (
            *base, "--output-mode", "rates-thrust", "--rate", "100", "--link-latency-ms", "10",
            "--link-jitter-ms", "2")
    load0 = os.getloadavg()[0]
    out: dict[str, object] = {}
    for name, a in cases.items():
        r = fly(*a)
        out[name] = {
            "flew_to_end": bool(r.get("ok")) and r.get("exit_code") == 0,
            "position_rms_m": r.get("position_rms_m"),
            "position_max_m": r.get("position_max_m"),
            "yaw_rms_rad": r.get("yaw_rms_rad"),
            "message": r.get("message"),
        }
        print(f"{name}: {out[name]}", file=sys.stderr)
    main_case = out["px4_rates_250hz"]
    assert isinstance(main_case, dict)
    rms = main_case["position_rms_m"]
    floors = {"px4_rates_250hz_rms_below_5mm": bool(main_case["flew_to_end"] and rms is not None
                                                   and rms < FLOOR_RMS_M),
              "px4_rates_250hz_rms_below_aim_0p5mm": bool(rms is not None and rms < AIM_RMS_M)}
    lat = out.get("px4_rates_250hz_latency10ms_jitter2ms")
    if isinstance(lat, dict):
        lat_rms = lat["position_rms_m"]
        floors["latency_flies_to_end_rms_below_2cm"] = bool(
            lat["flew_to_end"] and lat_rms is not None and lat_rms < FLOOR_LATENCY_RMS_M)
    out["floors"] = floors
    out["duration_s"] = float(dur)
    out["loadavg"] = [load0, os.getloadavg()[0]]
    print(json.dumps(out, indent=2))
    return 0 if all(floors[k] for k in floors if "aim" not in k) else 1


if __name__ == "__main__":
    raise SystemExit(main())
