"""Plots and a self-contained HTML report of analysed runs (:mod:`ucfas_mav.analysis.run`).

``write_report(analysis, out_dir)`` writes PNGs (3-D path against the reference and the
six-DOF tracking responses as in the paper's figures, drawn by :mod:`ucfas_mav.analysis.plots`;
errors, commands, latency, mode timeline) and ``report.html`` with the images embedded
(base64), the metrics, the timeline and the run metadata.
``write_comparison(analyses, out_dir)`` does the same for several runs side by side;
``summary_table(analyses)`` is the text table the CLI prints.

Matplotlib is used through ``matplotlib.figure.Figure`` (no pyplot state, no GUI
backend). Long series are thinned to at most ``MAX_PLOT_POINTS`` points per line.
"""

from __future__ import annotations

import contextlib
import html
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ucfas_mav.analysis.run import RunAnalysis

#: Points per line at most where a line is thinned by stride (smooth curves).
MAX_PLOT_POINTS = 3000
#: Buckets of :func:`envelope` (lines whose spikes matter).
ENVELOPE_BUCKETS = 1200
DPI = 100

# --- text table -------------------------------------------------------------------------


def _f(value: float | None, fmt: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return format(value, fmt)


def _modes_text(a: RunAnalysis) -> str:
    if not a.modes:
        return "-"
    parts = [m.mode + (" (armed)" if m.armed else "") for m in a.modes]
    return " -> ".join(parts) if len(parts) <= 6 else " -> ".join([*parts[:3], "...", *parts[-2:]])


def _outcome_text(run: dict[str, str]) -> str:
    """The run's outcome as its ``run`` metadata says it (a killed run: "incomplete: ...")."""
    outcome, code = run.get("outcome", ""), run.get("exit_code", "")
    if not code:
        return outcome or "-"
    return f"{outcome or '-'} (exit {code})"


def _rows(a: RunAnalysis) -> list[tuple[str, str]]:
    t = a.tracking
    tm = a.timing
    track_steps = sum(p.steps for p in a.phases if p.phase == a.tracking_phase)
    total_rx = a.messages_received + a.messages_lost
    rows = [
        ("outcome", _outcome_text(a.metadata)),
        ("steps", f"{a.steps} (track {track_steps})"),
        ("log duration", f"{a.duration_s:.2f} s"),
        ("messages", f"{a.messages}"),
        ("tracking window", "-" if t is None else
         f"track phase ({t.duration_s:.2f} s) after {t.settle_s:.1f} s: {t.samples} samples"),
        ("position RMS / max", "-" if t is None else f"{t.position_rms_m:.4g} / {t.position_max_m:.4g} m"),
        *(() if t is None or t.true_position_rms_m is None else (
            ("true position RMS / max", f"{t.true_position_rms_m:.4g} / {t.true_position_max_m:.4g} m "
             f"(ground truth, {t.true_samples} samples)"),)),
        ("axis RMS N / E / D", "-" if t is None else " / ".join(f"{v:.4g}" for v in t.axis_rms_m) + " m"),
        ("axis max N / E / D", "-" if t is None else " / ".join(f"{v:.4g}" for v in t.axis_max_m) + " m"),
        ("yaw RMS / max", "-" if t is None else f"{t.yaw_rms_rad:.4g} / {t.yaw_max_rad:.4g} rad"),
        ("saturated", ("- in track, " if t is None else f"{t.saturated_s:.3f} s in track, ")
         + f"{a.saturated_total_s:.3f} s all steps"),
        ("thrust RMS / max", "-" if t is None else
         f"{_f(t.effort_thrust_n_rms, '.4g')} / {_f(a.thrust_max_n, '.4g')} N"),
        ("torque RMS / max", "-" if t is None else
         f"{_f(t.effort_torque_nm_rms, '.4g')} / {_f(a.torque_max_nm, '.4g')} N m"),
        ("latency p50/p90/p99/max", "-" if tm is None else
         f"{tm.latency_p50_ms:.3f} / {tm.latency_p90_ms:.3f} / {tm.latency_p99_ms:.3f} / "
         f"{tm.latency_max_ms:.3f} ms"),
        ("setpoint period", "-" if tm is None else
         f"{_f(tm.period_mean_ms, '.3f')} ms mean, nominal {_f(tm.period_nominal_ms, '.3f')} ms "
         f"({tm.period_source})"),
        ("period jitter (std / max)", "-" if tm is None else
         f"{_f(tm.jitter_ms, '.3f')} / {_f(tm.jitter_max_ms, '.3f')} ms"),
        ("setpoint gaps", "-" if tm is None else
         f"{tm.setpoint_gaps} periods without a setpoint ({tm.period_clock} clock)"),
        ("longest gap while armed", "-" if tm is None or not math.isfinite(tm.max_setpoint_gap_armed_ms)
         else f"{tm.max_setpoint_gap_armed_ms:.1f} ms (ended in {tm.max_setpoint_gap_phase or '-'}; "
              "PX4 fails over after COM_OF_LOSS_T, 1 s by default)"),
        ("messages lost (rx)", f"{a.messages_lost} of {total_rx}"
         + (f" ({100.0 * a.messages_lost / total_rx:.2f} %)" if total_rx else "")),
        ("rejected frames (rx)", str(a.messages_rejected)),
        ("modes", _modes_text(a)),
    ]
    if not a.finished or a.truncated or a.corrupt_chunks or a.decode_errors or a.nonfinite_steps:
        rows.append(("warnings", f"finished={a.finished} truncated={a.truncated} "
                                 f"corrupt_chunks={a.corrupt_chunks} decode_errors={a.decode_errors} "
                                 f"nonfinite_steps={a.nonfinite_steps}"))
    return rows


def summary_table(analyses: Sequence[RunAnalysis]) -> str:
    """Plain-text summary: a label/value list for one run; for several, each run named by
    what differs and one narrow row per run (:func:`comparison_table`)."""
    if not analyses:
        return ""
    if len(analyses) > 1:
        return comparison_table(analyses)
    table = [["log", str(analyses[0].path)], *([label, value] for label, value in _rows(analyses[0]))]
    width = max(len(row[0]) for row in table)
    return "\n".join(f"{label.ljust(width)}  {value}".rstrip() for label, value in table)


def _run_name(a: RunAnalysis, all_runs: Sequence[RunAnalysis]) -> str:
    names = [r.path.stem for r in all_runs]
    return a.path.stem if names.count(a.path.stem) == 1 else str(a.path)


# --- plots ------------------------------------------------------------------------------


def _figure(width: float, height: float):  # -> matplotlib.figure.Figure
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=DPI, layout="constrained")


def _thin(n: int) -> slice:
    return slice(None, None, max(1, math.ceil(n / MAX_PLOT_POINTS)))


def envelope(*columns: np.ndarray, buckets: int = ENVELOPE_BUCKETS) -> np.ndarray:
    """Indices that keep, per bucket of consecutive samples, the first sample and each
    column's smallest and largest (NaN-aware): a thinned line keeps its spikes.

    Args:
        columns: (N,) or (N, k) arrays of one length.
        buckets: number of buckets (about 2 x buckets x columns indices come back).
    """
    n = len(columns[0]) if columns else 0
    if n <= 4 * buckets:
        return np.arange(n)
    b = math.ceil(n / buckets)
    m = n // b
    picks = [np.arange(0, n, b), np.arange(m * b, n), np.array([n - 1])]
    rows = np.arange(m) * b
    for c in columns:
        c2 = np.asarray(c, dtype=float).reshape(n, -1)
        for j in range(c2.shape[1]):
            block = c2[: m * b, j].reshape(m, b)
            ok = np.isfinite(block)
            if not ok.any():
                continue
            lo = np.where(ok, block, np.inf).argmin(axis=1)
            hi = np.where(ok, block, -np.inf).argmax(axis=1)
            picks += [rows + lo, rows + hi]
    return np.unique(np.concatenate(picks))


def _mark_phases(ax, a: RunAnalysis) -> None:
    """Shade the tracking phase on a vehicle-time axis."""
    for p in a.phases:
        if p.phase == a.tracking_phase:
            ax.axvspan(p.start_time_s, p.end_time_s, color="tab:green", alpha=0.07, lw=0)


def write_path_3d(a: RunAnalysis, path: Path) -> Path:
    """Flown path against the reference in 3-D (:func:`ucfas_mav.analysis.plots.plot_trajectory_3d`)."""
    from ucfas_mav.analysis.plots import plot_trajectory_3d

    s = a.series
    k = _thin(len(s))
    title = f"3-D path: {a.path.name}"
    return plot_trajectory_3d(s.position_ned_m[k], s.reference_ned_m[k], path, title=title)


def _gravity_mps2(a: RunAnalysis) -> float | None:
    """g of the run's recorded vehicle parameters (metadata ``vehicle_params``), or None."""
    try:
        g = float(json.loads(a.metadata.get("vehicle_params", "{}"))["gravity_mps2"])
    except (ValueError, TypeError, KeyError):
        return None
    return g if math.isfinite(g) and g > 0 else None


def reference_roll_pitch(acceleration_ned_mps2: np.ndarray, yaw_rad: np.ndarray,
                         gravity_mps2: float) -> np.ndarray:
    """Roll and pitch [rad] (Z-Y-X, FRD in NED) that fly each reference acceleration at its yaw
    (differential flatness, :func:`ucfas_mav.reference.flatness.reference_attitude`); (N, 2), NaN
    where the reference asks for no upright thrust or a value is not finite."""
    from ucfas_mav.core.types import ReferenceSample
    from ucfas_mav.reference.flatness import reference_attitude

    out = np.full((len(yaw_rad), 2), np.nan)
    zero = (0.0, 0.0, 0.0)
    for i, (acc, yaw) in enumerate(zip(acceleration_ned_mps2, yaw_rad)):
        if not (np.isfinite(acc).all() and math.isfinite(yaw)):
            continue
        ref = ReferenceSample(time_s=0.0, position_ned_m=zero, velocity_ned_mps=zero,
                              acceleration_ned_mps2=(float(acc[0]), float(acc[1]), float(acc[2])),
                              jerk_ned_mps3=zero, snap_ned_mps4=zero, yaw_rad=float(yaw),
                              yaw_rate_radps=0.0, yaw_accel_radps2=0.0)
        try:
            (roll, pitch, _), _ = reference_attitude(ref, gravity_mps2)
        except ValueError:
            continue
        out[i] = (roll, pitch)
    return out


def write_tracking(a: RunAnalysis, path: Path) -> Path:
    """Six-DOF tracking responses as in the paper's figure
    (:func:`ucfas_mav.analysis.plots.plot_tracking_responses`); the roll and pitch references are
    those that fly the logged reference acceleration (:func:`reference_roll_pitch`, needs the
    logged gravity), else left out."""
    from ucfas_mav.analysis.plots import plot_tracking_responses

    s = a.series
    k = _thin(len(s))
    ref_euler = np.full((len(s.time_s[k]), 3), np.nan)
    ref_euler[:, 2] = s.reference_yaw_rad[k]
    g = _gravity_mps2(a)
    if g is not None:
        ref_euler[:, :2] = reference_roll_pitch(
            s.reference_acceleration_ned_mps2[k], s.reference_yaw_rad[k], g
        )
    return plot_tracking_responses(s.time_s[k], s.position_ned_m[k], s.reference_ned_m[k], s.euler_rad[k],
                                   ref_euler, path, title=f"Tracking responses: {a.path.name}",
                                   time_label="vehicle time [s]")


#: MAVLink ATTITUDE_TARGET_TYPEMASK bits: body roll, pitch, yaw rate ignored.
_RATE_IGNORE_BITS = (1, 2, 4)
_AXES_NED = ("north", "east", "down")
_AXES_FRD = ("roll rate p", "pitch rate q", "yaw rate r")


def _legend_outside(ax, ncol: int = 4) -> None:
    """Legend above the axes, outside the data (never over a curve)."""
    ax.legend(loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=ncol, fontsize="small", frameon=False,
              borderaxespad=0.2)


def _host_axis(ax, a: RunAnalysis) -> None:
    """Host time from log start on the top edge of a vehicle-time axis."""
    s = a.series
    if not len(s):
        return
    sec = ax.secondary_xaxis("top", functions=(s.host_time_of, s.vehicle_time_of))
    sec.set_xlabel("host time from log start [s]", fontsize="small")
    sec.tick_params(labelsize="small")


def _tracking_scale(values: np.ndarray, tracking: np.ndarray) -> tuple[float, float] | None:
    """y-limits that show the tracking phase's values (a 15 % margin); None without them."""
    v = values[tracking]
    v = v[np.isfinite(v)]
    if not v.size:
        return None
    lo, hi = float(v.min()), float(v.max())
    pad = 0.15 * max(hi - lo, abs(hi), abs(lo), 1e-12)
    return lo - pad, hi + pad


def plot_errors(a: RunAnalysis):
    """Position error (flown minus reference) per NED axis and 3-D norm over the whole run,
    then over the tracking phase alone, and the wrapped yaw error there; every panel is
    scaled to the tracking phase (takeoff and touchdown transients beyond it are said, not
    drawn to scale)."""
    s = a.series
    fig = _figure(11.0, 9.0)
    ax1, ax2, ax3 = fig.subplots(3, 1, sharex=True)
    err_all = s.position_ned_m - s.reference_ned_m
    k = envelope(err_all, np.linalg.norm(err_all, axis=1))
    t = s.time_s[k]
    err = err_all[k]
    norm = np.linalg.norm(err, axis=1)
    for i, name in enumerate(_AXES_NED):
        ax1.plot(t, err[:, i], lw=0.8, label=name)
    ax1.plot(t, norm, color="black", lw=1.0, label="3-D norm")
    _mark_phases(ax1, a)
    ax1.set_ylabel("position error [m]")
    title = "whole run (shaded: tracking phase)"
    tr = s.tracking[k]
    lim = _tracking_scale(np.concatenate([err, norm[:, None]], axis=1).ravel(), np.repeat(tr, 4))
    if lim is not None:
        ax1.set_ylim(*lim)
        beyond = np.abs(norm) > max(abs(lim[0]), abs(lim[1]))
        if beyond.any():
            j = int(np.nanargmax(np.where(beyond, norm, -np.inf)))
            title += (f"; scaled to the tracking phase, off scale outside it: up to {norm[j]:.3g} m "
                      f"(t = {t[j]:.1f} s, {s.phase[k][j]})")
    ax1.set_title(title, fontsize="medium")
    _legend_outside(ax1)
    trk = s.tracking
    if trk.any():
        et_all = s.position_ned_m[trk] - s.reference_ned_m[trk]
        yaw_all = (s.euler_rad[trk, 2] - s.reference_yaw_rad[trk] + math.pi) % (2 * math.pi) - math.pi
        kt = envelope(et_all, np.linalg.norm(et_all, axis=1), yaw_all)
        tt = s.time_s[trk][kt]
        et = et_all[kt]
        for i, name in enumerate(_AXES_NED):
            ax2.plot(tt, et[:, i], lw=0.8, label=name)
        ax2.plot(tt, np.linalg.norm(et, axis=1), color="black", lw=1.0, label="3-D norm")
        ax3.plot(tt, yaw_all[kt], color="tab:purple", lw=0.8, label="yaw")
        if a.tracking is not None:
            for ax in (ax2, ax3):
                ax.axvspan(tt[0] + a.tracking.settle_s, tt[-1], color="tab:green", alpha=0.07, lw=0)
    ax2.set_ylabel("position error [m]")
    ax2.set_title("tracking phase (shaded: after settling, the statistics window)", fontsize="medium")
    ax3.set_ylabel("yaw error [rad]")
    ax3.set_xlabel("vehicle time [s]")
    for ax in (ax1, ax2, ax3):
        ax.grid(alpha=0.3)
    fig.suptitle(f"Tracking errors: {a.path.name}")
    return fig


def plot_velocity(a: RunAnalysis):
    """Flown velocity against the reference per NED axis, and the velocity error."""
    s = a.series
    fig = _figure(11.0, 9.0)
    axes = fig.subplots(4, 1, sharex=True)
    k = _thin(len(s))
    t = s.time_s[k]
    v, vr = s.velocity_ned_mps[k], s.reference_velocity_ned_mps[k]
    for i, name in enumerate(_AXES_NED):
        ax = axes[i]
        ax.plot(t, v[:, i], color="tab:blue", lw=2.2, alpha=0.55, label="flown")
        ax.plot(t, vr[:, i], color="black", lw=0.8, ls="--", label="reference")
        ax.set_ylabel(f"v {name} [m/s]")
    ev = v - vr
    for i, name in enumerate(_AXES_NED):
        axes[3].plot(t, ev[:, i], lw=0.8, label=name)
    axes[3].plot(t, np.linalg.norm(ev, axis=1), color="black", lw=1.0, label="3-D norm")
    lim = _tracking_scale(np.concatenate([ev, np.linalg.norm(ev, axis=1)[:, None]], axis=1).ravel(),
                          np.repeat(s.tracking[k], 4))
    if lim is not None:
        axes[3].set_ylim(*lim)
    axes[3].set_ylabel("velocity error [m/s]")
    axes[3].set_title("velocity error, scaled to the tracking phase", fontsize="medium")
    axes[3].set_xlabel("vehicle time [s]")
    _legend_outside(axes[0], 2)
    _legend_outside(axes[3], 4)
    for ax in axes:
        _mark_phases(ax, a)
        ax.grid(alpha=0.3)
    fig.suptitle(f"Velocity (NED) against the reference: {a.path.name}")
    return fig


def _rate_setpoint_columns(mask: np.ndarray) -> np.ndarray:
    """(M, 3) per ATTITUDE_TARGET: the body-rate setpoint of that axis is valid."""
    return np.stack([(mask & bit) == 0 for bit in _RATE_IGNORE_BITS], axis=1)


def plot_rates(a: RunAnalysis):
    """Body-rate setpoints against the measured rates (FRD): the rates the bridge sent
    (SET_ATTITUDE_TARGET, rates-thrust output), the setpoint the vehicle's rate controller
    reports using (ATTITUDE_TARGET, where its type_mask marks the rates valid), and the
    rates measured in the states the bridge flew on."""
    s, r = a.series, a.reports
    fig = _figure(11.0, 8.0)
    axes = fig.subplots(3, 1, sharex=True)
    k = _thin(len(s))
    notes = []
    valid = _rate_setpoint_columns(r.target_type_mask) if r is not None and r.target_time_s.size else None
    for i, name in enumerate(_AXES_FRD):
        ax = axes[i]
        ax.plot(s.time_s[k], s.rates_frd_radps[k, i], color="tab:blue", lw=2.0, alpha=0.55, label="measured")
        if r is not None and r.sent_time_s.size:
            ks = _thin(r.sent_time_s.size)
            ax.plot(r.sent_time_s[ks], r.sent_rates_frd_radps[ks, i], color="tab:orange", lw=0.8,
                    label="sent (SET_ATTITUDE_TARGET)")
        if valid is not None and valid[:, i].any():
            tt = np.where(valid[:, i], r.target_time_s, np.nan)
            ax.plot(tt, np.where(valid[:, i], r.target_rates_frd_radps[:, i], np.nan), color="black",
                    lw=0.8, ls="--", marker=".", ms=2, label="vehicle setpoint (ATTITUDE_TARGET)")
        ax.set_ylabel(f"{name} [rad/s]")
        _mark_phases(ax, a)
        ax.grid(alpha=0.3)
    if r is None or not r.target_time_s.size:
        notes.append("no ATTITUDE_TARGET in the log")
    elif valid is not None and not valid.any():
        notes.append("the vehicle's ATTITUDE_TARGET marks its body rates unused (type_mask): no rate "
                     "setpoint in this output mode")
    if r is None or not r.sent_time_s.size:
        notes.append("no SET_ATTITUDE_TARGET sent")
    _legend_outside(axes[0], 3)
    axes[-1].set_xlabel("vehicle time [s]")
    fig.suptitle("Body rates: setpoint against measured (FRD)" + ("\n" + "; ".join(notes) if notes else ""),
                 fontsize="medium")
    return fig


def plot_actuators(a: RunAnalysis):
    """Actuator outputs the vehicle reports (ACTUATOR_OUTPUT_STATUS), with motor saturation
    shaded (a motor at full output, or one at zero while another spins), and the thrust
    setpoint the vehicle reports (ATTITUDE_TARGET)."""
    r = a.reports
    fig = _figure(11.0, 6.5)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    title = "Actuator outputs (ACTUATOR_OUTPUT_STATUS)"
    if r is not None and r.output_time_s.size:
        t = r.output_time_s
        for j in range(r.outputs.shape[1]):
            ax1.plot(t, r.outputs[:, j], lw=0.9, label=f"output {j + 1}")
        sat = r.motors_saturated
        if sat.any():
            ax1.fill_between(t, 0, 1, where=sat, transform=ax1.get_xaxis_transform(), color="tab:red",
                             alpha=0.15, lw=0, label="motor saturated")
            dt = np.diff(t, append=t[-1])
            title += f"; saturated {float(dt[sat].sum()):.2f} s"
        if not r.outputs_normalised:
            title += " (not normalised: saturation not judged)"
        _legend_outside(ax1, 5)
    else:
        title += ": none in the log"
    ax1.set_ylabel("output")
    if r is not None and r.target_time_s.size:
        ax2.plot(r.target_time_s, r.target_thrust, color="black", lw=0.9, label="vehicle thrust setpoint")
    if r is not None and r.sent_time_s.size:
        ks = _thin(r.sent_time_s.size)
        ax2.plot(r.sent_time_s[ks], r.sent_thrust[ks], color="tab:orange", lw=0.8, label="thrust sent")
    if ax2.lines:
        _legend_outside(ax2, 2)
    ax2.set_ylabel("normalised thrust")
    ax2.set_xlabel("vehicle time [s]")
    for ax in (ax1, ax2):
        _mark_phases(ax, a)
        ax.grid(alpha=0.3)
    fig.suptitle(title, fontsize="medium")
    return fig


def plot_commands(a: RunAnalysis):
    """Commanded thrust and FRD torques; saturated steps marked."""
    s = a.series
    fig = _figure(11.0, 6.5)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    k = envelope(s.thrust_n, s.torque_frd_nm)
    t = s.time_s[k]
    ax1.plot(t, s.thrust_n[k], color="tab:blue", lw=0.9, label="thrust")
    for i, name in enumerate(("x (roll)", "y (pitch)", "z (yaw)")):
        ax2.plot(t, s.torque_frd_nm[k, i], lw=0.8, label=name)
    sat = s.saturated[k]
    if sat.any():
        for ax in (ax1, ax2):
            ax.fill_between(t, 0, 1, where=sat, transform=ax.get_xaxis_transform(), color="tab:red",
                            alpha=0.15, lw=0, label="saturated")
    for ax in (ax1, ax2):
        _mark_phases(ax, a)
        ax.grid(alpha=0.3)
    ax1.set_ylabel("thrust [N]")
    ax2.set_ylabel("torque FRD [N m]")
    ax2.set_xlabel("vehicle time [s]")
    _legend_outside(ax2, 4)
    fig.suptitle("Commands")
    return fig


def _axis_limit(values: np.ndarray) -> float:
    """Right edge of a distribution's axis: 1.3 x its 99.9th percentile (one outlier does
    not squash the rest; what lies beyond is said)."""
    v = values[np.isfinite(values)]
    if not v.size:
        return 1.0
    return float(max(1.3 * np.percentile(v, 99.9), 1e-9))


def _hist_clipped(ax, values: np.ndarray, color: str, *, log: bool = False, unit: str = "ms") -> None:
    v = values[np.isfinite(values)]
    if not v.size:
        return
    hi = _axis_limit(v)
    inside = v[v <= hi]
    ax.hist(inside, bins=np.linspace(0.0, hi, 101), color=color, alpha=0.8, log=log, histtype="stepfilled")
    ax.set_xlim(0.0, hi)
    beyond = v.size - inside.size
    if beyond:
        ax.text(0.99, 0.98, f"{beyond} beyond the axis (max {v.max():.3g} {unit})", transform=ax.transAxes,
                ha="right", va="top", fontsize="small",
                bbox={"facecolor": "white", "alpha": 0.8, "lw": 0})


def plot_latency(a: RunAnalysis):
    """Histogram of state-to-setpoint latency (host clock) and of the setpoint interval on
    the control clock (the vehicle's in lockstep, the host's in real time), each to 1.3 x
    its 99.9th percentile; in lockstep also the host pace of the loop."""
    s = a.series
    tm = a.timing
    lockstep = tm is not None and tm.period_clock == "vehicle"
    fig = _figure(12.0 if lockstep else 11.0, 4.5)
    axes = fig.subplots(1, 3 if lockstep else 2)
    ax1, ax2 = axes[0], axes[1]
    flight = s.phase != "preflight"
    if not flight.any():
        flight = np.ones(len(s), dtype=bool)
    _hist_clipped(ax1, s.latency_ms[flight], "tab:blue")
    if tm is not None:
        marks = (("p50", tm.latency_p50_ms, "-", "black"), ("p90", tm.latency_p90_ms, "--", "tab:red"),
                 ("p99", tm.latency_p99_ms, ":", "tab:purple"))
        for q, v, ls, c in marks:
            ax1.axvline(v, color=c, ls=ls, lw=1.2, label=f"{q} {v:.3f} ms")
        ax1.legend(fontsize="small", loc="center right")
    ax1.set_xlabel("state-to-setpoint latency [ms] (host clock)")
    ax1.set_ylabel("steps")
    ax1.grid(alpha=0.3)
    if lockstep:
        intervals = np.diff(s.time_s[flight]) * 1e3
        clock = "vehicle clock"
    else:
        intervals = np.diff(s.setpoint_sent_ns[flight]).astype(float) * 1e-6
        clock = "host clock"
    _hist_clipped(ax2, intervals, "tab:orange", log=True)
    if tm is not None and math.isfinite(tm.period_nominal_ms):
        ax2.axvline(tm.period_nominal_ms, color="black", ls="--", lw=1.0,
                    label=f"nominal {tm.period_nominal_ms:.3g} ms")
        ax2.axvline(1.5 * tm.period_nominal_ms, color="tab:red", ls=":", lw=1.0,
                    label=f"gap from 1.5 T ({tm.setpoint_gaps} periods)")
        ax2.set_xlim(0.0, max(ax2.get_xlim()[1], 2.0 * tm.period_nominal_ms))
        ax2.legend(fontsize="small", loc="center right")
    ax2.set_xlabel(f"setpoint interval [ms] ({clock})")
    ax2.set_ylabel("intervals")
    ax2.grid(alpha=0.3)
    if lockstep:
        ax3 = axes[2]
        _hist_clipped(ax3, np.diff(s.setpoint_sent_ns[flight]).astype(float) * 1e-6, "tab:gray", log=True)
        ax3.set_xlabel("setpoint interval [ms] (host clock)")
        ax3.set_title("lockstep: the host runs as fast as it can", fontsize="small")
        ax3.grid(alpha=0.3)
    fig.suptitle("Loop timing (flight steps)")
    return fig


def _armed_segments(a: RunAnalysis) -> list[tuple[float, float, str]]:
    out: list[tuple[float, float, str]] = []
    for m in a.modes:  # merge mode segments of equal arming state
        name = "armed" if m.armed else "disarmed"
        t0, t1 = _mode_span(a, m)
        if out and out[-1][2] == name:
            out[-1] = (out[-1][0], t1, name)
        else:
            out.append((t0, t1, name))
    return out


def _mode_span(a: RunAnalysis, m) -> tuple[float, float]:
    """A mode segment on the figure's time axis (vehicle time when known)."""
    if math.isfinite(m.start_time_s):
        return m.start_time_s, m.end_time_s
    return m.start_host_s, m.end_host_s


def refused_segments(a: RunAnalysis) -> list[tuple[float, float, str]]:
    """The refused heartbeats' claims (mode, arming) on the timeline's axis: what a spoofer
    or an echo showed and the bridge did not believe."""
    return [(*_mode_span(a, m), f"{m.mode} {'armed' if m.armed else 'disarmed'}") for m in a.refused_modes]


def timeline_title(a: RunAnalysis) -> str:
    """The timeline's title, with the refused heartbeats counted."""
    title = "Mode, arming and flight-plan phase"
    if a.refused_heartbeats:
        title += f" ({a.refused_heartbeats} heartbeats of the vehicle's ids refused by the bridge)"
    return title


def timeline_axis(a: RunAnalysis) -> str:
    """The timeline's clock: "vehicle" when the log has control steps, else "host"."""
    return "vehicle" if len(a.series) else "host"


def plot_timeline(a: RunAnalysis):
    """Vehicle mode, arming and flight-plan phase on vehicle time (host time on the top
    edge), every segment in the legend, arming changes marked and labelled."""
    from matplotlib.patches import Patch

    fig = _figure(11.0, 4.6)
    ax = fig.add_subplot()
    vehicle_axis = timeline_axis(a) == "vehicle"
    end = a.end_time_s if vehicle_axis else a.duration_s
    start = 0.0
    palettes = {"phase": "tab10", "mode": "Set2"}
    from matplotlib import colormaps

    colors: dict[tuple[str, str], object] = {}

    def color(row: str, name: str):
        if row == "armed":
            return "tab:green" if name == "armed" else "tab:gray"
        if row == "refused":
            return "tab:red"
        key = (row, name)
        if key not in colors:
            cmap = colormaps[palettes[row]]
            colors[key] = cmap(sum(1 for r, _ in colors if r == row) % cmap.N)
        return colors[key]

    phases = [((p.start_time_s, p.end_time_s) if vehicle_axis else (p.start_host_s, p.end_host_s), p.phase)
              for p in a.phases]
    rows = [("phase", [(t0, t1, n) for (t0, t1), n in phases]),
            ("armed", _armed_segments(a)),
            ("mode", [(*_mode_span(a, m), m.mode) for m in a.modes])]
    if a.refused_modes:  # apart from the vehicle's rows: the bridge never acted on them
        rows.append(("refused", refused_segments(a)))
    span = max(end - start, 1e-3)
    handles = []
    for y, (row, segs) in enumerate(rows):
        seen = []
        for t0, t1, name in segs:
            width = max(t1 - t0, span * 2e-3)  # a segment of one heartbeat stays visible
            ax.broken_barh([(t0, width)], (y - 0.38, 0.76), facecolors=color(row, name),
                           alpha=0.35 if row == "refused" else 0.85, edgecolor="white", lw=0.5,
                           hatch="//" if row == "refused" else None)
            if width > span * 0.011 * max(4, len(name)):
                ax.text(t0 + width / 2, y, name, ha="center", va="center", fontsize="small", clip_on=True)
            if name not in seen:
                seen.append(name)
        alpha = 0.35 if row == "refused" else 1.0
        handles += [Patch(facecolor=color(row, n), label=f"{row}: {n}", alpha=alpha) for n in seen]
    for t0, _, name in _armed_segments(a)[1:]:  # every arming change, the final disarm included
        ax.axvline(t0, color="tab:red" if name == "disarmed" else "tab:green", lw=1.2, ls="--")
        ax.annotate(name, (t0, len(rows) - 0.5), xytext=(3, 2), textcoords="offset points", fontsize="small",
                    color="tab:red" if name == "disarmed" else "tab:green", annotation_clip=False)
    ax.set_yticks(range(len(rows)), [f"refused ({a.refused_heartbeats})" if r[0] == "refused" else r[0]
                                     for r in rows])
    ax.set_ylim(-0.5, len(rows) - 0.5)
    ax.set_xlim(start, start + span * 1.01)
    ax.set_xlabel("vehicle time [s]" if vehicle_axis else "host time from log start [s] (no control steps)")
    ax.grid(axis="x", alpha=0.3)
    if vehicle_axis:
        _host_axis(ax, a)
    fig.legend(handles=handles, loc="outside lower center", ncol=min(6, max(1, len(handles))),
               fontsize="small", frameon=False)
    fig.suptitle(timeline_title(a))
    return fig


# --- comparison --------------------------------------------------------------------------


def _facets(a: RunAnalysis) -> dict[str, str]:
    """What a run was: trajectory, vehicle profile, output mode, controller, connection, rate."""
    md = a.metadata
    extra = {}
    with contextlib.suppress(ValueError):
        extra = json.loads(md.get("extra", "{}"))
    extra = extra if isinstance(extra, dict) else {}
    traj = md.get("trajectory", "")
    try:
        tree = json.loads(traj)
        traj = str(tree.get("name") or tree.get("type") or traj) if isinstance(tree, dict) else traj
    except ValueError:
        pass
    controller = md.get("controller_class", "").rsplit(":", 1)[-1].replace("Controller", "")
    try:
        cfg = json.loads(md.get("controller_config", "{}"))
        if isinstance(cfg, dict) and cfg.get("integral"):
            controller += "+integral"
    except ValueError:
        pass
    autopilot = md.get("autopilot", "")
    lockstep = str(extra.get("lockstep", md.get("lockstep", ""))).lower() in ("true", "1")
    if autopilot == "bundled":  # its ports are picked at random: the connection is how it ran
        connection = "bundled " + ("lockstep" if lockstep else "real time")
    else:
        connection = f"{autopilot} {md.get('connection', '')}".strip()
    return {"trajectory": traj, "profile": str(extra.get("vehicle_profile", "")),
            "output": md.get("output_mode", ""), "controller": controller, "connection": connection,
            "rate": f"{md['rate_hz']} Hz" if md.get("rate_hz") else ""}


def run_labels(analyses: Sequence[RunAnalysis]) -> tuple[list[str], list[str]]:
    """A name per run from what differs between the runs (trajectory, vehicle profile,
    output mode, controller, connection, rate), made unique by the log's name where needed;
    and the facets that differ. One run: its log's name."""
    if len(analyses) < 2:
        return [a.path.stem for a in analyses], []
    facets = [_facets(a) for a in analyses]
    differ = [k for k in facets[0] if len({f[k] for f in facets}) > 1]
    labels = [", ".join(f[k] for k in differ if f[k]) for f in facets]
    stems = [_run_name(a, analyses) for a in analyses]
    out = []
    for label, stem in zip(labels, stems):
        out.append(stem if not label else (label if labels.count(label) == 1 else f"{label} ({stem})"))
    # the same log given twice: its place on the command line tells them apart
    return [f"{x} #{i + 1}" if out.count(x) > 1 else x for i, x in enumerate(out)], differ


def run_colors(n: int) -> list[tuple[object, str]]:
    """n distinct (colour, line style) pairs: tab10 up to 10, tab20 up to 20, beyond that
    evenly spaced hues, with the line style cycling too."""
    from matplotlib import colormaps

    if n <= 10:
        cols = [colormaps["tab10"](i) for i in range(n)]
    elif n <= 20:
        cols = [colormaps["tab20"](i) for i in range(n)]
    else:
        cols = [colormaps["turbo"](0.05 + 0.9 * i / (n - 1)) for i in range(n)]
    styles = ("-", "--", "-.", ":")
    return [(c, styles[(i // 10) % len(styles)] if n > 10 else "-") for i, c in enumerate(cols)]


def plot_comparison(analyses: Sequence[RunAnalysis]):
    """Several runs: 3-D error norm over tracking time, latency distribution, key metrics."""
    fig = _figure(12.0, 9.0)
    gs = fig.add_gridspec(2, 2)
    ax_err = fig.add_subplot(gs[0, :])
    ax_lat = fig.add_subplot(gs[1, 0])
    ax_bar = fig.add_subplot(gs[1, 1])
    labels, differ = run_labels(analyses)
    styles = run_colors(len(analyses))
    smallest = math.inf
    lat_hi = 0.0
    beyond = 0
    for a, label, (c, ls) in zip(analyses, labels, styles):
        s = a.series
        tr = s.tracking
        if tr.any():
            t = s.time_s[tr]
            err = np.linalg.norm(s.position_ned_m[tr] - s.reference_ned_m[tr], axis=1)
            k = _thin(t.size)
            ax_err.plot(t[k] - t[0], err[k], lw=0.9, color=c, ls=ls, label=label)
            positive = err[err > 0]
            smallest = min(smallest, float(positive.min()) if positive.size else math.inf)
        lat = np.sort(s.latency_ms[np.isfinite(s.latency_ms)])
        if lat.size:
            k = _thin(lat.size)
            ax_lat.plot(lat[k], (np.arange(lat.size)[k] + 1) / lat.size, lw=1.0, color=c, ls=ls, label=label)
            lat_hi = max(lat_hi, _axis_limit(lat))
    for a in analyses:
        lat = a.series.latency_ms
        beyond += int(np.count_nonzero(lat[np.isfinite(lat)] > lat_hi))
    ax_err.set_xlabel("vehicle time since tracking start [s]")
    ax_err.set_ylabel("3-D position error [m]")
    if math.isfinite(smallest):  # symlog: exact zeros stay drawable, tiny errors stay visible
        ax_err.set_yscale("symlog", linthresh=smallest)
    ax_err.grid(alpha=0.3)
    if ax_err.lines:
        _legend_outside(ax_err, min(3, len(analyses)))
    ax_lat.set_xlabel("state-to-setpoint latency [ms]")
    ax_lat.set_ylabel("fraction of steps")
    if lat_hi > 0:
        ax_lat.set_xlim(0.0, lat_hi)
        if beyond:
            ax_lat.set_title(f"to 1.3 x the largest p99.9; {beyond} steps beyond", fontsize="small")
    ax_lat.grid(alpha=0.3)
    metrics = [("position RMS [m]", lambda a: a.tracking.position_rms_m if a.tracking else np.nan),
               ("position max [m]", lambda a: a.tracking.position_max_m if a.tracking else np.nan),
               ("yaw RMS [rad]", lambda a: a.tracking.yaw_rms_rad if a.tracking else np.nan)]
    x = np.arange(len(metrics))
    width = 0.8 / max(1, len(analyses))
    for i, (a, label, (c, _)) in enumerate(zip(analyses, labels, styles)):
        ax_bar.bar(x + i * width, [fn(a) for _, fn in metrics], width, color=c, label=label)
    ax_bar.set_xticks(x + width * (len(analyses) - 1) / 2, [m for m, _ in metrics], fontsize="small")
    ax_bar.set_yscale("log")
    ax_bar.grid(axis="y", alpha=0.3)
    ax_bar.legend(fontsize="x-small", ncol=1 if len(analyses) <= 6 else 2, loc="lower right")
    fig.suptitle("Runs compared (tracking phase; statistics after each run's settling time)"
                 + (f"\nruns differ in: {', '.join(differ)}" if differ else ""), fontsize="medium")
    return fig


# --- files --------------------------------------------------------------------------------

def _figure_writer(plot: Callable[[RunAnalysis], object]) -> Callable[[RunAnalysis, Path], Path]:
    def write(a: RunAnalysis, path: Path) -> Path:
        return _save(plot(a), path)

    return write


#: Report images: name -> writer(analysis, png path) -> path.
PLOTS: dict[str, Callable[[RunAnalysis, Path], Path]] = {
    "path_3d": write_path_3d,
    "tracking": write_tracking,
    "errors": _figure_writer(plot_errors),
    "velocity": _figure_writer(plot_velocity),
    "rates": _figure_writer(plot_rates),
    "actuators": _figure_writer(plot_actuators),
    "commands": _figure_writer(plot_commands),
    "latency": _figure_writer(plot_latency),
    "timeline": _figure_writer(plot_timeline),
}


@dataclass
class ReportFiles:
    """What a report wrote: the HTML file and the PNGs by plot name."""

    html: Path
    images: dict[str, Path] = field(default_factory=dict)


def default_report_dir(log_path: Path) -> Path:
    """``<log dir>/<log stem>_report/``."""
    return log_path.with_name(f"{log_path.stem}_report")


def _save(fig: object, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)  # type: ignore[attr-defined]
    return path


def _table(rows: Sequence[Sequence[object]], header: Sequence[str] | None = None) -> str:
    out = ["<table>"]
    if header:
        out.append("<tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr>")
    for row in rows:
        out.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


_CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1300px;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;padding:3px 8px;
text-align:left;vertical-align:top;font-size:0.9em}th{background:#f3f3f3}img{max-width:100%}
pre{white-space:pre-wrap;word-break:break-all;font-size:0.8em;margin:0}.plot{width:100%;margin:1em 0}
.note{color:#555;font-size:0.9em}"""


def _html_page(title: str, body: list[str], *, plotly: bool = False) -> str:
    script = ""
    if plotly:
        from ucfas_mav.analysis.interactive import plotly_script

        script = f"<script>{plotly_script()}</script>"
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{html.escape(title)}"
            f"</title><style>{_CSS}</style>{script}</head><body>\n<h1>{html.escape(title)}</h1>\n"
            + "\n".join(body) + "\n</body></html>\n")


def _metadata_rows(metadata: dict[str, str]) -> list[tuple[str, str]]:
    rows = []
    for key in sorted(metadata):
        value = metadata[key]
        try:
            tree = json.loads(value)
            if isinstance(tree, (dict, list)):
                value = json.dumps(tree, indent=1)
        except ValueError:
            pass
        rows.append((key, value))
    return rows


def interactive_figures(a: RunAnalysis) -> list[dict[str, object]]:
    """The report's interactive figures of one run (plotly figure dicts)."""
    from ucfas_mav.analysis import interactive as ia

    figs = []
    if len(a.series):
        s = a.series
        ref_euler = None
        g = _gravity_mps2(a)
        if g is not None:
            k = ia._k(len(s))
            ref_euler = reference_roll_pitch(s.reference_acceleration_ned_mps2[k], s.reference_yaw_rad[k], g)
        figs += [ia.figure_tracking(a, ref_euler), ia.figure_errors(a), ia.figure_velocity(a),
                 ia.figure_rates(a)]
        if a.reports is not None and a.reports.output_time_s.size:
            figs.append(ia.figure_actuators(a))
        figs += [ia.figure_commands(a), ia.figure_path_3d(a)]
    if a.modes or a.phases:
        figs.append(ia.figure_timeline(a))
    return figs


def _run_sections(a: RunAnalysis, images: dict[str, Path], figures: list[dict[str, object]],
                  prefix: str = "fig") -> list[str]:
    from ucfas_mav.analysis.interactive import html_figures

    body = [f"<p>Log <code>{html.escape(str(a.path))}</code>. Tracking statistics use the "
            f"<b>{html.escape(a.tracking_phase)}</b> phase only, after the settling time; "
            "loop timing uses every step after preflight, message loss every received frame. "
            "Every time axis is vehicle time; hover a curve for its host time.</p>",
            "<h2>Summary</h2>", _table(_rows(a), ["metric", "value"])]
    if figures:
        body += ["<h2>Figures</h2>",
                 "<p class=note>Drag to zoom, double-click to reset; the panels of a figure share their "
                 "time axis. Long series are thinned to at most "
                 f"{_max_html_points()} points per curve.</p>",
                 html_figures(figures, prefix)]
    if images:
        links = [f'<a href="{html.escape(p.name)}">{html.escape(name)}</a>' for name, p in images.items()]
        body += ["<h2>Static images</h2><p>" + " &middot; ".join(links) + "</p>"]
    if a.loss:
        body += ["<h2>Received frames per source</h2>",
                 _table([(s.sysid, s.compid, s.received, s.lost, f"{100 * s.loss_ratio:.3f} %")
                         for s in a.loss], ["sysid", "compid", "received", "lost", "loss"])]
    if a.modes:
        body += ["<h2>Mode and arming timeline</h2>",
                 f"<p>Vehicle {a.vehicle}, autopilot {a.autopilot}.</p>",
                 _table([(f"{m.start_time_s:.3f}", f"{m.end_time_s:.3f}", f"{m.start_host_s:.3f}",
                          f"{m.end_host_s:.3f}", m.mode, "yes" if m.armed else "no",
                          m.custom_mode, m.base_mode, m.system_status, m.heartbeats) for m in a.modes],
                        ["start vehicle [s]", "end vehicle [s]", "start host [s]", "end host [s]", "mode",
                         "armed", "custom_mode", "base_mode", "system_status", "heartbeats"])]
        if not a.heartbeat_verdicts:
            body += ["<p>This log does not record which heartbeats the bridge believed: the timeline "
                     "takes every heartbeat of the vehicle's ids.</p>"]
    if a.refused_modes:
        body += ["<h2>Refused heartbeats</h2>",
                 f"<p>{a.refused_heartbeats} heartbeats with the vehicle's ids that the bridge's heartbeat "
                 "gate refused (not the vehicle's own: a spoofer, a router's echo). The bridge never acted "
                 "on them; the timeline above leaves them out.</p>",
                 _table([(f"{m.start_time_s:.3f}", f"{m.end_time_s:.3f}", f"{m.start_host_s:.3f}",
                          f"{m.end_host_s:.3f}", m.mode, "yes" if m.armed else "no",
                          m.custom_mode, m.base_mode, m.system_status, m.heartbeats)
                         for m in a.refused_modes],
                        ["start vehicle [s]", "end vehicle [s]", "start host [s]", "end host [s]",
                         "mode claimed", "armed claimed", "custom_mode", "base_mode", "system_status",
                         "heartbeats"])]
    if a.phases:
        body += ["<h2>Flight-plan phases</h2>",
                 _table([(p.phase, p.first_step, p.last_step, p.steps, f"{p.start_time_s:.3f}",
                          f"{p.end_time_s:.3f}", f"{p.start_host_s:.3f}", f"{p.end_host_s:.3f}")
                         for p in a.phases],
                        ["phase", "first step", "last step", "steps", "start vehicle [s]", "end vehicle [s]",
                         "start host [s]", "end host [s]"])]
    body += ["<h2>Messages per topic</h2>", _table(sorted(a.topics.items()), ["topic", "messages"])]
    if a.metadata:
        rows = _metadata_rows(a.metadata)
        body += ["<h2>Run metadata</h2>", "<table><tr><th>key</th><th>value</th></tr>"
                 + "".join(f"<tr><td>{html.escape(k)}</td><td><pre>{html.escape(v)}</pre></td></tr>"
                           for k, v in rows) + "</table>"]
    return body


def _max_html_points() -> int:
    from ucfas_mav.analysis.interactive import MAX_POINTS

    return MAX_POINTS


_RENDER_JOB: RunAnalysis | None = None


def _render_one(name: str, path: Path) -> Path:
    assert _RENDER_JOB is not None
    return PLOTS[name](_RENDER_JOB, path)


def render_pngs(a: RunAnalysis, paths: dict[str, Path], *, workers: int | None = None) -> dict[str, Path]:
    """Render the named :data:`PLOTS` to their paths, spread over up to ``workers`` processes
    (default: the CPUs, at most 4). Rendering is CPU-bound Python, so processes, not threads;
    the children are forked and inherit the analysis (where fork is unavailable, or for one
    worker, the figures are rendered here in turn)."""
    global _RENDER_JOB
    import multiprocessing
    import os

    if workers is None:
        workers = min(4, os.cpu_count() or 1, len(paths))
    if workers <= 1 or len(paths) <= 1 or "fork" not in multiprocessing.get_all_start_methods():
        return {name: PLOTS[name](a, path) for name, path in paths.items()}
    from concurrent.futures import ProcessPoolExecutor

    # the slowest first, so the last to finish is a short one
    order = sorted(paths, key=lambda n: -_RENDER_COST.get(n, 1.0))
    _warm_up()  # imports and fonts once here, not once per child
    _RENDER_JOB = a
    try:
        ctx = multiprocessing.get_context("fork")
        with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
            done = {name: pool.submit(_render_one, name, paths[name]) for name in order}
            return {name: done[name].result() for name in paths}
    finally:
        _RENDER_JOB = None


def _warm_up() -> None:
    import io

    import mpl_toolkits.mplot3d  # noqa: F401  (the 3-D projection)

    fig = _figure(1.0, 1.0)
    ax = fig.add_subplot()
    ax.plot([0, 1], [0, 1], label="x")
    ax.legend()
    ax.set_title("warm-up")
    fig.savefig(io.BytesIO(), format="png")


#: Relative rendering cost of the figures (measured on a 100 s flight), for scheduling.
_RENDER_COST = {"tracking": 4.0, "latency": 2.5, "errors": 2.5, "path_3d": 2.0, "velocity": 2.0,
                "rates": 1.5, "actuators": 1.0, "commands": 1.0, "timeline": 1.0}


def write_report(a: RunAnalysis, out_dir: Path | None = None, *, plots: bool = True) -> ReportFiles:
    """Write the PNGs and ``report.html`` for one run into ``out_dir`` (created).

    ``report.html`` is self-contained (plotly.js inlined): the summary, the interactive
    figures and the tables; the PNGs beside it are linked. ``plots=False``: no PNGs and no
    figures, tables only. Default ``out_dir``: :func:`default_report_dir` of the log.
    """
    out = Path(out_dir) if out_dir is not None else default_report_dir(a.path)
    out.mkdir(parents=True, exist_ok=True)
    names: list[str] = []
    if plots and len(a.series):
        names = [n for n in PLOTS if not (n == "timeline" and not (a.modes or a.phases))
                 and not (n == "actuators" and (a.reports is None or not a.reports.output_time_s.size))]
    elif plots and a.modes:
        names = ["timeline"]
    images = render_pngs(a, {n: out / f"{n}.png" for n in names})
    figures = interactive_figures(a) if plots else []
    page = out / "report.html"
    page.write_text(_html_page(f"ucfas-mav run analysis: {a.path.name}", _run_sections(a, images, figures),
                               plotly=bool(figures)), encoding="utf-8")
    return ReportFiles(html=page, images=images)


def _compare_rows(analyses: Sequence[RunAnalysis]) -> tuple[list[str], list[list[str]]]:
    header = ["run", "pos RMS [m]", "pos max [m]", "yaw RMS [rad]", "sat [s]", "lat p50 [ms]", "lat p99 [ms]",
              "gaps", "lost", "steps"]
    rows = []
    for i, a in enumerate(analyses):
        t, tm = a.tracking, a.timing
        track = ["-"] * 4 if t is None else [f"{t.position_rms_m:.3g}", f"{t.position_max_m:.3g}",
                                              f"{t.yaw_rms_rad:.3g}", f"{t.saturated_s:.2f}"]
        timing = ["-"] * 3 if tm is None else [f"{tm.latency_p50_ms:.3f}", f"{tm.latency_p99_ms:.3f}",
                                               str(tm.setpoint_gaps)]
        rows.append([str(i + 1), *track, *timing, str(a.messages_lost), str(a.steps)])
    return header, rows


def comparison_table(analyses: Sequence[RunAnalysis]) -> str:
    """Several runs: each run's name (what differs) and log, then one narrow row per run."""
    labels, differ = run_labels(analyses)
    lines = ["runs" + (f" (differ in: {', '.join(differ)})" if differ else "") + ":"]
    lines += [f"  {i + 1}  {label}  [{a.path}]" for i, (a, label) in enumerate(zip(analyses, labels))]
    header, rows = _compare_rows(analyses)
    table = [header, *rows]
    widths = [max(len(r[i]) for r in table) for i in range(len(header))]
    lines.append("")
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths)).rstrip() for r in table]
    return "\n".join(lines)


def write_comparison(analyses: Sequence[RunAnalysis], out_dir: Path, *, plots: bool = True) -> ReportFiles:
    """Write ``comparison.png`` and ``comparison.html`` (runs named by what differs, a table,
    the interactive error figure) into ``out_dir``."""
    from ucfas_mav.analysis.interactive import figure_comparison, html_figures

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    images: dict[str, Path] = {}
    labels, differ = run_labels(analyses)
    if plots:
        images["comparison"] = _save(plot_comparison(analyses), out / "comparison.png")
    per_run = [_rows(a) for a in analyses]
    names = [label for label, _ in per_run[0]]
    values = [dict(r) for r in per_run]
    body = ["<p>Tracking statistics use each run's tracking phase only, after its settling time."
            + (f" The runs differ in: {html.escape(', '.join(differ))}." if differ else "") + "</p>",
            _table([(i + 1, label, str(a.path)) for i, (a, label) in enumerate(zip(analyses, labels))],
                   ["run", "name", "log"]),
            _table(_compare_rows(analyses)[1], _compare_rows(analyses)[0]),
            "<h2>Every metric</h2>",
            _table([(name, *(v.get(name, "-") for v in values)) for name in names],
                   ["metric", *(str(i + 1) for i in range(len(analyses)))])]
    if plots:
        body.append(html_figures([figure_comparison(analyses, labels)], "cmp"))
        body += [f'<p><a href="{html.escape(p.name)}">{html.escape(n)}.png</a></p>'
                 for n, p in images.items()]
    page = out / "comparison.html"
    page.write_text(_html_page("ucfas-mav runs compared", body, plotly=plots), encoding="utf-8")
    return ReportFiles(html=page, images=images)
