"""``analyze BRIDGE.mcap --vehicle-log FILE``: the bridge's record joined with the autopilot's
log (:mod:`ucfas_mav.analysis.vehicle_join`), as a figure, a JSON file and a few lines.

Figure ``vehicle_log.png``: per body axis the rate setpoint the bridge sent (steps, on the
vehicle time of the state it answers), the setpoint the autopilot reports using (dots, on
its report time; a line where it is a derived target joined at the fitted lag, ArduCopter's
``RATE.RDes``) and the rate it measured; the normalised thrust sent and used (DataFlash: the
throttle in and out, ``CTUN``); the latency from the state a setpoint answers to its report
in use. One time axis: vehicle time since boot [s].
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ucfas_mav.analysis.run import RunAnalysis
from ucfas_mav.analysis.vehicle_join import SetpointJoin, SetpointSeries, held, join_setpoints, response_error
from ucfas_mav.analysis.vehicle_log import VehicleLog, VehicleLogReadError, read_vehicle_log

__all__ = ["VehicleJoinError", "VehicleJoinReport", "join_vehicle_log", "write_vehicle_join"]


@dataclass(frozen=True)
class VehicleJoinReport:
    """A flight's bridge record joined with the autopilot's log.

    Attributes:
        vehicle: the autopilot's log as read.
        join: sent and used setpoints matched.
        response_rms_frd_radps: RMS of measured minus used body rate over the overlap, per
            axis [rad/s] (None without measured rates).
        bridge_latency_ms_p50: the bridge's own share of the latency, state received to
            setpoint sent on the host clock, median [ms] (None without steps).
        throttle_in_minus_sent_rms: where the log has its own throttle series (DataFlash
            ``CTUN.ThI``): RMS over the overlap of that throttle minus the thrust sent one
            shift (:attr:`SetpointJoin.shift_source`) earlier (None otherwise).
    """

    vehicle: VehicleLog
    join: SetpointJoin
    response_rms_frd_radps: list[float | None]
    bridge_latency_ms_p50: float | None
    throttle_in_minus_sent_rms: float | None = None

    def to_dict(self) -> dict[str, object]:
        d: dict[str, object] = {
            "vehicle_log": str(self.vehicle.path),
            "format": self.vehicle.format,
            "used_source": self.vehicle.used_source,
            "clock": "vehicle time since boot (SET_ATTITUDE_TARGET time_boot_ms; the autopilot's log stamps: "
                     "ULog timestamp, DataFlash TimeUS, MAVLink time_boot_ms)",
        }
        d.update(self.join.to_dict())
        d["response_rms_radps"] = self.response_rms_frd_radps
        d["bridge_latency_ms_p50"] = self.bridge_latency_ms_p50
        d["throttle_in_minus_sent_rms"] = self.throttle_in_minus_sent_rms
        return d

    def describe(self) -> str:
        d = self.join.to_dict()

        def f(x: object, spec: str = ".3g") -> str:
            return "-" if x is None else format(x, spec)

        lines = [
            f"vehicle log {self.vehicle.path.name} ({self.vehicle.format}, used setpoints from "
            f"{self.vehicle.used_source}): {d['used_in_overlap']} used during the flight, "
            f"{d['matched']} matched a sent setpoint exactly, {d['unmatched_in_overlap']} did not",
            f"  latency state -> in use [ms]: min {f(d['latency_ms_min'])}  p50 {f(d['latency_ms_p50'])}  "
            f"p90 {f(d['latency_ms_p90'])}  max {f(d['latency_ms_max'])}  (bridge's share p50 "
            f"{f(self.bridge_latency_ms_p50)})",
            "  used - sent RMS [rad/s] roll/pitch/yaw: "
            + " / ".join(f(x) for x in d["error_rates_rms_radps"])
            + f"  thrust: {f(d['error_thrust_rms'])}",
            "  measured - used RMS [rad/s] roll/pitch/yaw: "
            + " / ".join(f(x) for x in self.response_rms_frd_radps),
            f"  fitted lag sent -> used [ms]: {f(d['fit_lag_ms'])} (RMS {f(d['fit_rms_radps'])} rad/s); "
            f"used - sent taken at the {'fitted lag' if d['error_at'] == 'fit' else 'matched latency'}"
            + (f"; throttle in - sent RMS {f(self.throttle_in_minus_sent_rms)}"
               if self.vehicle.throttle_time_s.size else ""),
        ]
        if d["matched"] == 0 and d["error_at"] != "fit":
            lines.append("  warning: no setpoint the autopilot used is one the bridge sent: another flight, "
                         "or the autopilot replaced every setpoint")
        return "\n".join(lines)


class VehicleJoinError(VehicleLogReadError):
    """The bridge log and the vehicle log cannot be joined (no body-rate setpoints sent)."""


def _sent_series(a: RunAnalysis) -> SetpointSeries:
    r = a.reports
    if r is None or r.sent_time_s.size == 0:
        mode = a.metadata.get("output_mode", "")
        raise VehicleJoinError(
            f"{a.path}: the bridge sent no body-rate setpoints (SET_ATTITUDE_TARGET)"
            + (f"; this flight's output mode is {mode}" if mode else "")
            + ": the join compares body-rate setpoints (fly --output-mode rates-thrust)"
        )
    return SetpointSeries.of(r.sent_time_s, r.sent_rates_frd_radps, r.sent_thrust)


def join_vehicle_log(a: RunAnalysis, vehicle_log: str | Path) -> VehicleJoinReport:
    """Join an analysed bridge log with the autopilot's log of the same flight.

    Raises:
        VehicleLogReadError: the vehicle log cannot be read, or the bridge sent no rate setpoints.
    """
    sent = _sent_series(a)
    vehicle = read_vehicle_log(vehicle_log)
    join = join_setpoints(sent, vehicle.used)
    lo, hi = join.overlap_s
    rms: list[float | None] = [None, None, None]
    if vehicle.rate_time_s.size and math.isfinite(lo):
        inside = (vehicle.rate_time_s >= lo) & (vehicle.rate_time_s <= hi)
        err = response_error(vehicle.used, vehicle.rate_time_s[inside], vehicle.rates_frd_radps[inside])
        for k in range(3):
            e = err[:, k][np.isfinite(err[:, k])]
            rms[k] = float(np.sqrt(np.mean(e * e))) if e.size else None
    lat = a.series.latency_ms[np.isfinite(a.series.latency_ms)]
    return VehicleJoinReport(vehicle, join, rms, float(np.median(lat)) if lat.size else None,
                             _throttle_rms(join, vehicle))


def _shift_s(join: SetpointJoin) -> float:
    return join.fit_lag_s if join.shift_source == "fit" else (
        join.median_latency_s if math.isfinite(join.median_latency_s) else 0.0)


def _throttle_rms(join: SetpointJoin, vehicle: VehicleLog) -> float | None:
    """RMS of the log's throttle in minus the thrust sent one shift earlier, over the overlap."""
    lo, hi = join.overlap_s
    t = vehicle.throttle_time_s
    if not t.size or not math.isfinite(lo):
        return None
    inside = (t >= lo) & (t <= hi)
    sent = held(join.sent.time_s, join.sent.thrust, t[inside] - _shift_s(join) + 1e-7)
    e = vehicle.throttle_in[inside] - sent
    e = e[np.isfinite(e)]
    return float(np.sqrt(np.mean(e * e))) if e.size else None


def write_vehicle_join(report: VehicleJoinReport, out_dir: Path, *, plots: bool = True) -> list[Path]:
    """Write ``vehicle_log.json`` (and ``vehicle_log.png``) into ``out_dir``; the paths."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / "vehicle_log.json"]
    paths[0].write_text(json.dumps(report.to_dict(), indent=1, allow_nan=False) + "\n", encoding="utf-8")
    if plots:
        paths.append(_figure(report, out_dir / "vehicle_log.png"))
    return paths


def _figure(report: VehicleJoinReport, path: Path) -> Path:
    j, v = report.join, report.vehicle
    lo, hi = j.overlap_s
    margin = 0.5 if math.isfinite(lo) else 0.0
    fig = Figure(figsize=(11, 11), layout="constrained")
    axes = fig.subplots(5, 1)
    sent, used = j.sent, j.used

    def window(t: np.ndarray) -> np.ndarray:
        return (t >= lo - margin) & (t <= hi + margin) if math.isfinite(lo) else np.ones(t.size, dtype=bool)

    ws, wu, wr = window(sent.time_s), window(used.time_s), window(v.rate_time_s)
    matched = j.match >= 0
    for k, name in enumerate(("roll", "pitch", "yaw")):
        ax = axes[k]
        ax.step(sent.time_s[ws], np.degrees(sent.rates_frd_radps[ws, k]), where="post", lw=1.0,
                color="tab:blue", label="sent (bridge), at its state's time")
        if v.rate_time_s.size:
            ax.plot(v.rate_time_s[wr], np.degrees(v.rates_frd_radps[wr, k]), lw=0.8, color="tab:green",
                    alpha=0.8, label="measured (autopilot)")
        if j.shift_source == "fit":  # a derived rate target (ArduCopter RATE): a line, not matches
            ax.plot(used.time_s[wu], np.degrees(used.rates_frd_radps[wu, k]), lw=0.9, color="tab:orange",
                    label=f"used (autopilot {v.used_source}), fitted lag {j.fit_lag_s * 1e3:.3g} ms")
        else:
            ax.plot(used.time_s[wu & matched], np.degrees(used.rates_frd_radps[wu & matched, k]), ".", ms=4,
                    color="tab:orange", label=f"used (autopilot {v.used_source}), matched")
        if j.shift_source != "fit" and np.any(wu & ~matched):
            ax.plot(used.time_s[wu & ~matched], np.degrees(used.rates_frd_radps[wu & ~matched, k]), "x", ms=4,
                    color="tab:red", label="used, no sent setpoint has its values")
        ax.set_ylabel(f"{name} rate [deg/s]")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="upper left", fontsize=7, ncols=2)
    ax = axes[3]
    ax.step(sent.time_s[ws], sent.thrust[ws], where="post", lw=1.0, color="tab:blue", label="sent")
    if np.isfinite(used.thrust).any():
        ax.plot(used.time_s[wu], used.thrust[wu], ".", ms=4, color="tab:orange", label="used")
    elif v.throttle_time_s.size:
        wt = window(v.throttle_time_s)
        ax.plot(v.throttle_time_s[wt], v.throttle_in[wt], ".-", ms=3, lw=0.8, color="tab:orange",
                label="throttle in (autopilot CTUN.ThI)")
        ax.plot(v.throttle_time_s[wt], v.throttle_out[wt], lw=0.8, color="tab:green",
                label="throttle out (autopilot CTUN.ThO)")
    else:
        ax.text(0.01, 0.9, f"no thrust setpoint in the {v.format} log", transform=ax.transAxes, fontsize=8)
    ax.set_ylabel("thrust [0..1]")
    ax.set_xlabel("vehicle time since boot [s]")
    ax.legend(loc="upper left", fontsize=7)
    ax.grid(alpha=0.3)
    for a in axes[:4]:
        if math.isfinite(lo):
            a.set_xlim(lo - margin, hi + margin)
    ax = axes[4]
    lat = j.overlap_latency_s * 1e3
    if lat.size:
        top = float(np.percentile(lat, 99.5))
        ax.hist(np.clip(lat, None, top), bins=60, color="tab:orange")
        ax.axvline(float(np.median(lat)), color="black", lw=1.0, ls="--",
                   label=f"median {np.median(lat):.3g} ms")
        ax.legend(fontsize=7)
    else:
        note = "no used setpoint matched a sent one"
        if math.isfinite(j.fit_lag_s):
            note += f"; fitted lag sent -> used {j.fit_lag_s * 1e3:.3g} ms (RMS {j.fit_rms_radps:.3g} rad/s)"
        ax.text(0.01, 0.5, note, transform=ax.transAxes)
    ax.set_xlabel("latency: state's vehicle time -> reported in use [ms] "
                  "(99.5th percentile and above in the last bin)")
    ax.set_ylabel("setpoints")
    fig.suptitle(f"what the autopilot did with each setpoint: {v.path.name}")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
