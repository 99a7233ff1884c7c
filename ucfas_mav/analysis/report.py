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

import base64
import html
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ucfas_mav.analysis.run import RunAnalysis

MAX_PLOT_POINTS = 20_000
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


def _rows(a: RunAnalysis) -> list[tuple[str, str]]:
    t = a.tracking
    tm = a.timing
    track_steps = sum(p.steps for p in a.phases if p.phase == a.tracking_phase)
    total_rx = a.messages_received + a.messages_lost
    rows = [
        ("steps", f"{a.steps} (track {track_steps})"),
        ("log duration", f"{a.duration_s:.2f} s"),
        ("messages", f"{a.messages}"),
        ("tracking window", "-" if t is None else
         f"track phase ({t.duration_s:.2f} s) after {t.settle_s:.1f} s: {t.samples} samples"),
        ("position RMS / max", "-" if t is None else f"{t.position_rms_m:.4g} / {t.position_max_m:.4g} m"),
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
        ("missed periods (> 1.5 T)", "-" if tm is None else f"{tm.missed_periods} ({tm.period_clock} clock)"),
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
    """Plain-text table: one column per run (a label/value list for one run)."""
    if not analyses:
        return ""
    per_run = [_rows(a) for a in analyses]
    labels = [label for label, _ in per_run[0]]
    for rows in per_run[1:]:
        labels += [label for label, _ in rows if label not in labels]
    values = [dict(rows) for rows in per_run]
    header = ["", *(_run_name(a, analyses) for a in analyses)]
    table = [header] + [[label, *(v.get(label, "-") for v in values)] for label in labels]
    if len(analyses) == 1:
        table[0] = ["log", str(analyses[0].path)]
    widths = [max(len(row[i]) for row in table) for i in range(len(table[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in table]
    return "\n".join(lines)


def _run_name(a: RunAnalysis, all_runs: Sequence[RunAnalysis]) -> str:
    names = [r.path.stem for r in all_runs]
    return a.path.stem if names.count(a.path.stem) == 1 else str(a.path)


# --- plots ------------------------------------------------------------------------------


def _figure(width: float, height: float):  # -> matplotlib.figure.Figure
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=DPI, layout="constrained")


def _thin(n: int) -> slice:
    return slice(None, None, max(1, math.ceil(n / MAX_PLOT_POINTS)))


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
    (differential flatness, :func:`ucfas_mav.simulation.reference_attitude`); (N, 2), NaN
    where the reference asks for no upright thrust or a value is not finite."""
    from ucfas_mav.core.types import ReferenceSample
    from ucfas_mav.simulation import reference_attitude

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
                                   ref_euler, path, title=f"Tracking responses: {a.path.name}")


def plot_errors(a: RunAnalysis):
    """Position error (flown minus reference) per NED axis and 3-D norm over the whole run,
    then over the tracking phase alone (its own scale), and the wrapped yaw error there."""
    s = a.series
    fig = _figure(11.0, 8.5)
    ax1, ax2, ax3 = fig.subplots(3, 1)
    k = _thin(len(s))
    t = s.time_s[k]
    err = s.position_ned_m[k] - s.reference_ned_m[k]
    for i, name in enumerate(("north", "east", "down")):
        ax1.plot(t, err[:, i], lw=0.8, label=name)
    ax1.plot(t, np.linalg.norm(err, axis=1), color="black", lw=1.0, label="3-D norm")
    _mark_phases(ax1, a)
    ax1.set_ylabel("position error [m]")
    ax1.set_title("whole run (shaded: tracking phase)", fontsize="medium")
    ax1.legend(loc="best", fontsize="small", ncol=4)
    tr = s.tracking
    if tr.any():
        kt = _thin(int(tr.sum()))
        tt = s.time_s[tr][kt]
        et = s.position_ned_m[tr][kt] - s.reference_ned_m[tr][kt]
        for i, name in enumerate(("north", "east", "down")):
            ax2.plot(tt, et[:, i], lw=0.8, label=name)
        ax2.plot(tt, np.linalg.norm(et, axis=1), color="black", lw=1.0, label="3-D norm")
        yaw_err = (s.euler_rad[tr, 2][kt] - s.reference_yaw_rad[tr][kt] + math.pi) % (2 * math.pi) - math.pi
        ax3.plot(tt, yaw_err, color="tab:purple", lw=0.8)
        if a.tracking is not None:
            for ax in (ax2, ax3):
                ax.axvspan(tt[0] + a.tracking.settle_s, tt[-1], color="tab:green", alpha=0.07, lw=0)
    ax2.set_ylabel("position error [m]")
    ax2.set_title("tracking phase (shaded: after settling, the statistics window)", fontsize="medium")
    ax3.set_ylabel("yaw error [rad]")
    ax3.set_xlabel("vehicle time [s]")
    for ax in (ax1, ax2, ax3):
        ax.grid(alpha=0.3)
    fig.suptitle("Tracking errors")
    return fig


def plot_commands(a: RunAnalysis):
    """Commanded thrust and FRD torques; saturated steps marked."""
    s = a.series
    fig = _figure(11.0, 6.5)
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    k = _thin(len(s))
    t = s.time_s[k]
    ax1.plot(t, s.thrust_n[k], color="tab:blue", lw=0.9)
    for i, name in enumerate(("x (roll)", "y (pitch)", "z (yaw)")):
        ax2.plot(t, s.torque_frd_nm[k, i], lw=0.8, label=name)
    sat = s.saturated[k]
    if sat.any():
        for ax in (ax1, ax2):
            lo, hi = ax.get_ylim()
            ax.fill_between(t, lo, hi, where=sat, color="tab:red", alpha=0.15, lw=0, label="saturated")
            ax.set_ylim(lo, hi)
    for ax in (ax1, ax2):
        _mark_phases(ax, a)
        ax.grid(alpha=0.3)
    ax1.set_ylabel("thrust [N]")
    ax2.set_ylabel("torque FRD [N m]")
    ax2.set_xlabel("vehicle time [s]")
    ax2.legend(loc="best", fontsize="small", ncol=4)
    fig.suptitle("Commands")
    return fig


def plot_latency(a: RunAnalysis):
    """Histogram of state-to-setpoint latency and of the setpoint interval."""
    s = a.series
    fig = _figure(11.0, 4.5)
    ax1, ax2 = fig.subplots(1, 2)
    lat = s.latency_ms[np.isfinite(s.latency_ms)]
    if lat.size:
        ax1.hist(lat, bins=min(100, max(10, lat.size // 20)), color="tab:blue", alpha=0.8)
    tm = a.timing
    if tm is not None:
        for q, v in (("p50", tm.latency_p50_ms), ("p90", tm.latency_p90_ms), ("p99", tm.latency_p99_ms)):
            ax1.axvline(v, color="black", ls=":", lw=1.0)
            ax1.text(v, ax1.get_ylim()[1] * 0.95, q, rotation=90, va="top", ha="right", fontsize="small")
    ax1.set_xlabel("state-to-setpoint latency [ms]")
    ax1.set_ylabel("steps")
    ax1.grid(alpha=0.3)
    intervals = np.diff(s.setpoint_sent_ns).astype(float) * 1e-6
    if intervals.size:
        ax2.hist(intervals, bins=min(100, max(10, intervals.size // 20)), color="tab:orange", alpha=0.8,
                 log=True)
        if tm is not None and math.isfinite(tm.period_nominal_ms):
            ax2.axvline(tm.period_nominal_ms, color="black", ls="--", lw=1.0, label="nominal")
            ax2.axvline(1.5 * tm.period_nominal_ms, color="tab:red", ls=":", lw=1.0, label="missed (1.5 T)")
            ax2.legend(fontsize="small")
    ax2.set_xlabel("setpoint interval [ms]")
    ax2.set_ylabel("intervals")
    ax2.grid(alpha=0.3)
    fig.suptitle("Loop timing")
    return fig


def plot_timeline(a: RunAnalysis):
    """Vehicle mode, arming and flight-plan phase against host time."""
    fig = _figure(11.0, 3.2)
    ax = fig.add_subplot()
    colors = [f"C{i}" for i in range(10)]
    names: dict[str, str] = {}

    def color(name: str) -> str:
        if name not in names:
            names[name] = colors[len(names) % len(colors)]
        return names[name]

    end = a.duration_s
    armed: list[tuple[float, float, str]] = []
    for m in a.modes:  # merge mode segments of equal arming state
        name = "armed" if m.armed else "disarmed"
        if armed and armed[-1][2] == name:
            armed[-1] = (armed[-1][0], m.end_host_s, name)
        else:
            armed.append((m.start_host_s, m.end_host_s, name))
    rows = [("phase", [(p.start_host_s, p.end_host_s, p.phase) for p in a.phases]),
            ("armed", armed),
            ("mode", [(m.start_host_s, m.end_host_s, m.mode) for m in a.modes])]
    fixed = {"1:armed": "tab:green", "1:disarmed": "tab:gray"}
    for y, (_, segs) in enumerate(rows):
        for t0, t1, name in segs:
            width = max(t1 - t0, end * 1e-3)
            key = f"{y}:{name}"
            ax.broken_barh([(t0, width)], (y - 0.4, 0.8), facecolors=fixed.get(key) or color(key), alpha=0.8)
            if width > end * 0.012 * max(4, len(name)):
                ax.text(t0 + width / 2, y, name, ha="center", va="center", fontsize="small", clip_on=True)
    ax.set_yticks(range(len(rows)), [r[0] for r in rows])
    ax.set_xlim(0.0, max(end, 1e-3))
    ax.set_xlabel("host time from log start [s]")
    ax.grid(axis="x", alpha=0.3)
    ax.set_title("Mode, arming and phase timeline")
    return fig


def plot_comparison(analyses: Sequence[RunAnalysis]):
    """Several runs: 3-D error norm over tracking time, latency distribution, key metrics."""
    fig = _figure(12.0, 8.0)
    gs = fig.add_gridspec(2, 2)
    ax_err = fig.add_subplot(gs[0, :])
    ax_lat = fig.add_subplot(gs[1, 0])
    ax_bar = fig.add_subplot(gs[1, 1])
    labels = [_run_name(a, analyses) for a in analyses]
    smallest = math.inf
    for a, label in zip(analyses, labels):
        s = a.series
        tr = s.tracking
        if tr.any():
            t = s.time_s[tr]
            err = np.linalg.norm(s.position_ned_m[tr] - s.reference_ned_m[tr], axis=1)
            k = _thin(t.size)
            ax_err.plot(t[k] - t[0], err[k], lw=0.9, label=label)
            positive = err[err > 0]
            smallest = min(smallest, float(positive.min()) if positive.size else math.inf)
        lat = np.sort(s.latency_ms[np.isfinite(s.latency_ms)])
        if lat.size:
            k = _thin(lat.size)
            ax_lat.plot(lat[k], (np.arange(lat.size)[k] + 1) / lat.size, lw=1.0, label=label)
    ax_err.set_xlabel("time since tracking start [s]")
    ax_err.set_ylabel("3-D position error [m]")
    if math.isfinite(smallest):  # symlog: exact zeros stay drawable, tiny errors stay visible
        ax_err.set_yscale("symlog", linthresh=smallest)
    ax_err.grid(alpha=0.3)
    ax_err.legend(fontsize="small")
    ax_lat.set_xlabel("state-to-setpoint latency [ms]")
    ax_lat.set_ylabel("fraction of steps")
    ax_lat.grid(alpha=0.3)
    metrics = [("position RMS [m]", lambda a: a.tracking.position_rms_m if a.tracking else np.nan),
               ("position max [m]", lambda a: a.tracking.position_max_m if a.tracking else np.nan),
               ("yaw RMS [rad]", lambda a: a.tracking.yaw_rms_rad if a.tracking else np.nan)]
    x = np.arange(len(metrics))
    width = 0.8 / max(1, len(analyses))
    for i, (a, label) in enumerate(zip(analyses, labels)):
        ax_bar.bar(x + i * width, [fn(a) for _, fn in metrics], width, label=label)
    ax_bar.set_xticks(x + width * (len(analyses) - 1) / 2, [m for m, _ in metrics], fontsize="small")
    ax_bar.set_yscale("log")
    ax_bar.grid(axis="y", alpha=0.3)
    fig.suptitle("Runs compared (tracking phase; statistics after each run's settling time)")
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


def _img(path: Path, alt: str) -> str:
    data = base64.b64encode(path.read_bytes()).decode("ascii")
    return f'<figure><img alt="{html.escape(alt)}" src="data:image/png;base64,{data}"></figure>'


def _table(rows: Sequence[Sequence[object]], header: Sequence[str] | None = None) -> str:
    out = ["<table>"]
    if header:
        out.append("<tr>" + "".join(f"<th>{html.escape(str(h))}</th>" for h in header) + "</tr>")
    for row in rows:
        out.append("<tr>" + "".join(f"<td>{html.escape(str(c))}</td>" for c in row) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


_CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1200px;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em}td,th{border:1px solid #ccc;padding:3px 8px;
text-align:left;vertical-align:top;font-size:0.9em}th{background:#f3f3f3}img{max-width:100%}
pre{white-space:pre-wrap;word-break:break-all;font-size:0.8em;margin:0}figure{margin:1em 0}"""


def _html_page(title: str, body: list[str]) -> str:
    return (f"<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{html.escape(title)}"
            f"</title><style>{_CSS}</style></head><body>\n<h1>{html.escape(title)}</h1>\n"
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


def _run_sections(a: RunAnalysis, images: dict[str, Path]) -> list[str]:
    body = [f"<p>Log <code>{html.escape(str(a.path))}</code>. Tracking statistics use the "
            f"<b>{html.escape(a.tracking_phase)}</b> phase only, after the settling time; "
            "loop timing uses every step after preflight, message loss every received frame.</p>",
            "<h2>Summary</h2>", _table(_rows(a), ["metric", "value"])]
    for name in ("path_3d", "tracking", "errors", "commands", "latency", "timeline"):
        if name in images:
            body.append(_img(images[name], name))
    if a.loss:
        body += ["<h2>Received frames per source</h2>",
                 _table([(s.sysid, s.compid, s.received, s.lost, f"{100 * s.loss_ratio:.3f} %")
                         for s in a.loss], ["sysid", "compid", "received", "lost", "loss"])]
    if a.modes:
        body += ["<h2>Mode and arming timeline</h2>",
                 f"<p>Vehicle {a.vehicle}, autopilot {a.autopilot}; host time from log start.</p>",
                 _table([(f"{m.start_host_s:.3f}", f"{m.end_host_s:.3f}", m.mode, "yes" if m.armed else "no",
                          m.custom_mode, m.base_mode, m.system_status, m.heartbeats) for m in a.modes],
                        ["start [s]", "end [s]", "mode", "armed", "custom_mode", "base_mode", "system_status",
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


def write_report(a: RunAnalysis, out_dir: Path | None = None, *, plots: bool = True) -> ReportFiles:
    """Write the PNGs and ``report.html`` for one run into ``out_dir`` (created).

    Default ``out_dir``: :func:`default_report_dir` of the log.
    """
    out = Path(out_dir) if out_dir is not None else default_report_dir(a.path)
    out.mkdir(parents=True, exist_ok=True)
    images: dict[str, Path] = {}
    if plots and len(a.series):
        for name, write in PLOTS.items():
            if name == "timeline" and not (a.modes or a.phases):
                continue
            images[name] = write(a, out / f"{name}.png")
    elif plots and a.modes:
        images["timeline"] = PLOTS["timeline"](a, out / "timeline.png")
    page = out / "report.html"
    page.write_text(_html_page(f"ucfas-mav run analysis: {a.path.name}", _run_sections(a, images)),
                    encoding="utf-8")
    return ReportFiles(html=page, images=images)


def write_comparison(analyses: Sequence[RunAnalysis], out_dir: Path, *, plots: bool = True) -> ReportFiles:
    """Write ``comparison.png`` and ``comparison.html`` (side-by-side table) into ``out_dir``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    images: dict[str, Path] = {}
    if plots:
        images["comparison"] = _save(plot_comparison(analyses), out / "comparison.png")
    per_run = [_rows(a) for a in analyses]
    labels = [label for label, _ in per_run[0]]
    values = [dict(r) for r in per_run]
    body = ["<p>Tracking statistics use each run's tracking phase only, after its settling time.</p>",
            _table([(label, *(v.get(label, "-") for v in values)) for label in labels],
                   ["metric", *(_run_name(a, analyses) for a in analyses)])]
    body += [_img(p, n) for n, p in images.items()]
    body.append("<h2>Logs</h2>" + _table([(_run_name(a, analyses), str(a.path)) for a in analyses],
                                          ["run", "file"]))
    page = out / "comparison.html"
    page.write_text(_html_page("ucfas-mav runs compared", body), encoding="utf-8")
    return ReportFiles(html=page, images=images)
