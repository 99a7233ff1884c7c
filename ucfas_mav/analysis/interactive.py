"""Interactive, zoomable figures of an analysed run for the HTML report (plotly.js).

Each ``figure_*`` function returns a plotly figure as a plain dict (``data``, ``layout``);
:func:`html_figures` turns a list of them into HTML ``<div>``s with the data as typed arrays
(base64 float32, which plotly.js reads natively), and :func:`plotly_script` is the
plotly.js bundle of the installed ``plotly`` package, inlined once per page so the report
opens offline. Building the dicts here (instead of through ``plotly.graph_objects``) skips
plotly's per-property validation, which would cost seconds on a long flight.

Every time axis is **vehicle time** [s]; hovering a step series shows its host time [s
from log start] too. Zoom a panel by dragging; panels of one figure share their x axis;
double-click resets.
"""

from __future__ import annotations

import base64
import json
import math
from collections.abc import Sequence

import numpy as np

from ucfas_mav.analysis.run import RunAnalysis

#: Points per trace at most (long series are thinned evenly).
MAX_POINTS = 6000
_NED = ("north", "east", "down")
_FRD = ("p (roll rate)", "q (pitch rate)", "r (yaw rate)")


def _arr(values: np.ndarray) -> dict[str, str]:
    """A plotly.js typed array (float32, base64); NaN stays NaN (a gap in the line)."""
    a = np.ascontiguousarray(np.asarray(values, dtype="<f4"))
    return {"dtype": "f4", "bdata": base64.b64encode(a.tobytes()).decode("ascii")}


def _k(n: int) -> slice:
    return slice(None, None, max(1, math.ceil(n / MAX_POINTS)))


def _line(
    x: np.ndarray,
    y: np.ndarray,
    name: str,
    axis: int,
    *,
    color: str | None = None,
    width: float = 1.2,
    dash: str | None = None,
    host: np.ndarray | None = None,
    group: str | None = None,
    show: bool = True,
    mode: str = "lines",
) -> dict[str, object]:
    tr: dict[str, object] = {
        "type": "scattergl",
        "mode": mode,
        "x": _arr(x),
        "y": _arr(y),
        "name": name,
        "xaxis": "x" if axis == 1 else f"x{axis}",
        "yaxis": "y" if axis == 1 else f"y{axis}",
        "line": {"width": width},
    }
    if color:
        tr["line"]["color"] = color  # type: ignore[index]
    if dash:
        tr["line"]["dash"] = dash  # type: ignore[index]
    if group:
        tr["legendgroup"] = group
        tr["showlegend"] = show
    if host is not None:
        tr["customdata"] = _arr(host)
        tr["hovertemplate"] = (
            "%{y:.6g}<br>vehicle %{x:.3f} s, host %{customdata:.3f} s<extra>" + name + "</extra>"
        )
    return tr


def _stacked(
    title: str,
    ylabels: Sequence[str],
    traces: list[dict[str, object]],
    *,
    height_px: int = 0,
    shapes: list[dict[str, object]] | None = None,
    xlabel: str = "vehicle time [s]",
) -> dict[str, object]:
    """Panels stacked vertically with one shared, zoomable x axis."""
    n = len(ylabels)
    gap = 0.04 if n > 1 else 0.0
    h = (1.0 - gap * (n - 1)) / n
    layout: dict[str, object] = {
        "title": {"text": title},
        "height": height_px or 180 + 170 * n,
        "hovermode": "closest",
        "legend": {"orientation": "h", "y": 1.0, "yanchor": "bottom", "x": 0.0},
        "margin": {"t": 90, "r": 20},
        "shapes": shapes or [],
    }
    for i, label in enumerate(ylabels):
        k = i + 1
        top = 1.0 - i * (h + gap)
        ax = "" if k == 1 else str(k)
        layout[f"yaxis{ax}"] = {"title": {"text": label}, "domain": [top - h, top], "anchor": f"x{ax}"}
        xa: dict[str, object] = {"anchor": f"y{ax}", "showticklabels": k == n}
        if k > 1:
            xa["matches"] = "x"
        if k == n:
            xa["title"] = {"text": xlabel}
        layout[f"xaxis{ax}"] = xa
    return {"data": traces, "layout": layout}


def _phase_shapes(a: RunAnalysis, n_axes: int) -> list[dict[str, object]]:
    """The tracking phase shaded on every panel."""
    out = []
    for p in a.phases:
        if p.phase == a.tracking_phase:
            for k in range(1, n_axes + 1):
                ax = "" if k == 1 else str(k)
                out.append(
                    {
                        "type": "rect",
                        "xref": f"x{ax}",
                        "yref": f"y{ax} domain",
                        "x0": p.start_time_s,
                        "x1": p.end_time_s,
                        "y0": 0,
                        "y1": 1,
                        "fillcolor": "green",
                        "opacity": 0.07,
                        "line": {"width": 0},
                        "layer": "below",
                    }
                )
    return out


def figure_tracking(a: RunAnalysis, reference_euler_rad: np.ndarray | None = None) -> dict[str, object]:
    """North, east, altitude, roll, pitch, yaw: flown against the reference."""
    s = a.series
    k = _k(len(s))
    t, host = s.time_s[k], s.host_s[k]
    e = s.euler_rad[k].copy()
    e[:, 2] = np.unwrap(e[:, 2]) if len(e) else e[:, 2]
    ref_e = np.full_like(e, np.nan)
    ref_e[:, 2] = s.reference_yaw_rad[k]
    if reference_euler_rad is not None:
        ref_e[:, :2] = reference_euler_rad[:, :2]
    if len(e) and np.isfinite(ref_e[0, 2]):
        e[:, 2] += 2 * np.pi * np.round((ref_e[0, 2] - e[0, 2]) / (2 * np.pi))
    rows = [
        ("north [m]", s.position_ned_m[k, 0], s.reference_ned_m[k, 0]),
        ("east [m]", s.position_ned_m[k, 1], s.reference_ned_m[k, 1]),
        ("altitude -z [m]", -s.position_ned_m[k, 2], -s.reference_ned_m[k, 2]),
        ("roll [deg]", np.degrees(e[:, 0]), np.degrees(ref_e[:, 0])),
        ("pitch [deg]", np.degrees(e[:, 1]), np.degrees(ref_e[:, 1])),
        ("yaw [deg]", np.degrees(e[:, 2]), np.degrees(ref_e[:, 2])),
    ]
    traces = []
    for i, (_, flown, ref) in enumerate(rows):
        traces.append(
            _line(t, flown, "flown", i + 1, color="#1f77b4", width=2.5, host=host, group="flown", show=i == 0)
        )
        if np.isfinite(ref).any():
            traces.append(
                _line(
                    t,
                    ref,
                    "reference",
                    i + 1,
                    color="black",
                    width=1.0,
                    dash="dash",
                    host=host,
                    group="reference",
                    show=i == 0,
                )
            )
    return _stacked("Tracking responses", [r[0] for r in rows], traces, shapes=_phase_shapes(a, 6))


def figure_errors(a: RunAnalysis) -> dict[str, object]:
    """Position error per NED axis and its norm, yaw error, over the whole run."""
    s = a.series
    from ucfas_mav.analysis.report import envelope

    k = envelope(s.position_ned_m - s.reference_ned_m, buckets=MAX_POINTS // 2)
    t, host = s.time_s[k], s.host_s[k]
    err = s.position_ned_m[k] - s.reference_ned_m[k]
    yaw = (s.euler_rad[k, 2] - s.reference_yaw_rad[k] + np.pi) % (2 * np.pi) - np.pi
    colors = ("#1f77b4", "#ff7f0e", "#2ca02c")
    traces = [
        _line(t, err[:, i], n, 1, color=c, width=1.0, host=host) for i, (n, c) in enumerate(zip(_NED, colors))
    ]
    traces.append(_line(t, np.linalg.norm(err, axis=1), "3-D norm", 1, color="black", host=host))
    traces.append(_line(t, yaw, "yaw error", 2, color="#9467bd", width=1.0, host=host))
    fig = _stacked(
        "Tracking errors (shaded: tracking phase; y scaled to it, zoom out for takeoff and landing)",
        ["position error [m]", "yaw error [rad]"],
        traces,
        shapes=_phase_shapes(a, 2),
    )
    tr = s.tracking[k]
    for axis, values in (
        ("yaxis", np.concatenate([err, np.linalg.norm(err, axis=1)[:, None]], axis=1)[tr]),
        ("yaxis2", yaw[tr]),
    ):
        v = values[np.isfinite(values)]
        if v.size:
            lo, hi = float(v.min()), float(v.max())
            pad = 0.15 * max(hi - lo, abs(lo), abs(hi), 1e-12)
            fig["layout"][axis]["range"] = [lo - pad, hi + pad]  # type: ignore[index]
    return fig


def figure_velocity(a: RunAnalysis) -> dict[str, object]:
    s = a.series
    k = _k(len(s))
    t, host = s.time_s[k], s.host_s[k]
    traces = []
    for i, _name in enumerate(_NED):
        traces.append(
            _line(
                t,
                s.velocity_ned_mps[k, i],
                "flown",
                i + 1,
                color="#1f77b4",
                width=2.5,
                host=host,
                group="flown",
                show=i == 0,
            )
        )
        traces.append(
            _line(
                t,
                s.reference_velocity_ned_mps[k, i],
                "reference",
                i + 1,
                color="black",
                dash="dash",
                host=host,
                group="reference",
                show=i == 0,
            )
        )
    return _stacked(
        "Velocity (NED) against the reference",
        [f"v {n} [m/s]" for n in _NED],
        traces,
        shapes=_phase_shapes(a, 3),
    )


def figure_rates(a: RunAnalysis) -> dict[str, object]:
    s, r = a.series, a.reports
    k = _k(len(s))
    traces = []
    for i, _name in enumerate(_FRD):
        traces.append(
            _line(
                s.time_s[k],
                s.rates_frd_radps[k, i],
                "measured",
                i + 1,
                color="#1f77b4",
                width=2.5,
                host=s.host_s[k],
                group="measured",
                show=i == 0,
            )
        )
        if r is not None and r.sent_time_s.size:
            ks = _k(r.sent_time_s.size)
            traces.append(
                _line(
                    r.sent_time_s[ks],
                    r.sent_rates_frd_radps[ks, i],
                    "sent (SET_ATTITUDE_TARGET)",
                    i + 1,
                    color="#ff7f0e",
                    width=1.0,
                    group="sent",
                    show=i == 0,
                )
            )
        if r is not None and r.target_time_s.size:
            valid = (r.target_type_mask & (1 << i)) == 0
            if valid.any():
                traces.append(
                    _line(
                        r.target_time_s,
                        np.where(valid, r.target_rates_frd_radps[:, i], np.nan),
                        "vehicle setpoint (ATTITUDE_TARGET)",
                        i + 1,
                        color="black",
                        dash="dash",
                        group="target",
                        show=i == 0,
                        mode="lines+markers",
                    )
                )
    return _stacked(
        "Body rates (FRD): setpoint against measured",
        [f"{n} [rad/s]" for n in _FRD],
        traces,
        shapes=_phase_shapes(a, 3),
    )


def figure_actuators(a: RunAnalysis) -> dict[str, object]:
    r = a.reports
    traces = []
    shapes = []
    if r is not None and r.output_time_s.size:
        for j in range(r.outputs.shape[1]):
            traces.append(_line(r.output_time_s, r.outputs[:, j], f"output {j + 1}", 1, width=1.0))
        sat = r.motors_saturated
        if sat.any():
            edges = np.flatnonzero(np.diff(np.r_[0, sat.astype(int), 0]))
            t = np.r_[r.output_time_s, r.output_time_s[-1]]
            for a0, a1 in zip(edges[::2], edges[1::2]):
                shapes.append(
                    {
                        "type": "rect",
                        "xref": "x",
                        "yref": "y domain",
                        "x0": float(t[a0]),
                        "x1": float(t[a1]),
                        "y0": 0,
                        "y1": 1,
                        "fillcolor": "red",
                        "opacity": 0.15,
                        "line": {"width": 0},
                    }
                )
        if r.target_time_s.size:
            traces.append(
                _line(r.target_time_s, r.target_thrust, "vehicle thrust setpoint", 2, color="black")
            )
        if r.sent_time_s.size:
            ks = _k(r.sent_time_s.size)
            traces.append(_line(r.sent_time_s[ks], r.sent_thrust[ks], "thrust sent", 2, color="#ff7f0e"))
    return _stacked(
        "Actuator outputs (ACTUATOR_OUTPUT_STATUS; red: motor saturated)",
        ["output", "normalised thrust"],
        traces,
        shapes=shapes + _phase_shapes(a, 2),
    )


def figure_commands(a: RunAnalysis) -> dict[str, object]:
    s = a.series
    k = _k(len(s))
    t, host = s.time_s[k], s.host_s[k]
    traces = [_line(t, s.thrust_n[k], "thrust", 1, host=host)]
    for i, name in enumerate(("x (roll)", "y (pitch)", "z (yaw)")):
        traces.append(_line(t, s.torque_frd_nm[k, i], f"torque {name}", 2, width=1.0, host=host))
    return _stacked("Commands", ["thrust [N]", "torque FRD [N m]"], traces, shapes=_phase_shapes(a, 2))


def figure_timeline(a: RunAnalysis) -> dict[str, object]:
    """Mode, arming and phase as horizontal bars on vehicle time (hover: host time too)."""
    from ucfas_mav.analysis.report import (
        _armed_segments,
        _mode_span,
        refused_segments,
        timeline_axis,
        timeline_title,
    )

    vehicle_axis = timeline_axis(a) == "vehicle"
    rows = [
        (
            "phase",
            [
                ((p.start_time_s, p.end_time_s) if vehicle_axis else (p.start_host_s, p.end_host_s), p.phase)
                for p in a.phases
            ],
        ),
        ("armed", [((t0, t1), n) for t0, t1, n in _armed_segments(a)]),
        ("mode", [(_mode_span(a, m), m.mode) for m in a.modes]),
    ]
    if a.refused_modes:  # apart from the vehicle's rows: the bridge never acted on them
        rows.append(("refused", [((t0, t1), n) for t0, t1, n in refused_segments(a)]))
    palette = (
        "#1f77b4",
        "#ff7f0e",
        "#2ca02c",
        "#d62728",
        "#9467bd",
        "#8c564b",
        "#e377c2",
        "#7f7f7f",
        "#bcbd22",
        "#17becf",
    )
    fixed = {("armed", "armed"): "#2ca02c", ("armed", "disarmed"): "#7f7f7f"}
    traces = []
    for row, segs in rows:
        names = list(dict.fromkeys(n for _, n in segs))
        for j, name in enumerate(names):
            spans = [(t0, t1) for (t0, t1), n in segs if n == name]
            host = [(float(a.series.host_time_of(t0)) if vehicle_axis else t0) for t0, _ in spans]
            traces.append(
                {
                    "type": "bar",
                    "orientation": "h",
                    "y": [row] * len(spans),
                    "x": [max(t1 - t0, 1e-3) for t0, t1 in spans],
                    "base": [t0 for t0, _ in spans],
                    "name": f"{row}: {name}",
                    "customdata": host,
                    "marker": {"color": "#d62728", "opacity": 0.4, "pattern": {"shape": "/"}}
                    if row == "refused" else {"color": fixed.get((row, name), palette[j % len(palette)])},
                    "hovertemplate": f"{row}: {name}<br>from %{{base:.3f}} s (host %{{customdata:.3f}} s)"
                    "<br>for %{x:.3f} s<extra></extra>",
                }
            )
    shapes = []
    for t0, _, name in _armed_segments(a)[1:]:
        shapes.append(
            {
                "type": "line",
                "xref": "x",
                "yref": "paper",
                "x0": t0,
                "x1": t0,
                "y0": 0,
                "y1": 1,
                "line": {"color": "red" if name == "disarmed" else "green", "dash": "dash", "width": 1.5},
            }
        )
    layout = {
        "title": {"text": timeline_title(a)},
        "barmode": "overlay",
        "height": 360,
        "xaxis": {"title": {"text": "vehicle time [s]" if vehicle_axis else "host time from log start [s]"}},
        "yaxis": {"categoryorder": "array", "categoryarray": ["phase", "armed", "mode", "refused"]},
        "legend": {"orientation": "h", "y": -0.3},
        "shapes": shapes,
        "margin": {"t": 60},
    }
    return {"data": traces, "layout": layout}


def figure_path_3d(a: RunAnalysis) -> dict[str, object]:
    s = a.series
    k = _k(len(s))
    p, r = s.position_ned_m[k], s.reference_ned_m[k]
    traces = [
        {
            "type": "scatter3d",
            "mode": "lines",
            "name": "flown",
            "x": _arr(p[:, 1]),
            "y": _arr(p[:, 0]),
            "z": _arr(-p[:, 2]),
            "line": {"width": 6, "color": "#1f77b4"},
        },
        {
            "type": "scatter3d",
            "mode": "lines",
            "name": "reference",
            "x": _arr(r[:, 1]),
            "y": _arr(r[:, 0]),
            "z": _arr(-r[:, 2]),
            "line": {"width": 2, "color": "black", "dash": "dash"},
        },
    ]
    layout = {
        "title": {"text": "3-D path (east, north, altitude)"},
        "height": 650,
        "scene": {
            "xaxis": {"title": {"text": "east [m]"}},
            "yaxis": {"title": {"text": "north [m]"}},
            "zaxis": {"title": {"text": "altitude [m]"}},
            "aspectmode": "data",
        },
    }
    return {"data": traces, "layout": layout}


def figure_comparison(analyses: Sequence[RunAnalysis], labels: Sequence[str]) -> dict[str, object]:
    """3-D error norm of each run over its tracking phase (time since its start)."""
    traces = []
    for a, label in zip(analyses, labels):
        s = a.series
        tr = s.tracking
        if tr.any():
            t = s.time_s[tr]
            k = _k(t.size)
            err = np.linalg.norm(s.position_ned_m[tr] - s.reference_ned_m[tr], axis=1)
            traces.append(_line(t[k] - t[0], err[k], label, 1))
    fig = _stacked(
        "3-D position error, tracking phase",
        ["3-D position error [m]"],
        traces,
        xlabel="vehicle time since tracking start [s]",
        height_px=520,
    )
    fig["layout"]["yaxis"]["type"] = "log"  # type: ignore[index]
    return fig


def plotly_script() -> str:
    """The plotly.js bundle shipped with the installed ``plotly`` package."""
    from plotly.offline import get_plotlyjs

    return get_plotlyjs()


def html_figures(figures: Sequence[dict[str, object]], prefix: str = "fig") -> str:
    """``<div>``s and ``<script>``s drawing the figures (plotly.js must be loaded before)."""
    parts = []
    config = json.dumps({"responsive": True, "displaylogo": False, "scrollZoom": True})
    for i, fig in enumerate(figures):
        div = f"{prefix}{i}"
        # a JavaScript literal, not JSON text: NaN is a valid value there (a gap); "</" is escaped
        # so no string can close the script element
        data = json.dumps(fig["data"], default=float).replace("</", "<\\/")
        layout = json.dumps(fig["layout"], default=float).replace("</", "<\\/")
        parts.append(
            f'<div id="{div}" class="plot"></div>\n<script>Plotly.newPlot("{div}", {data}, {layout}, '
            f"{config});</script>"
        )
    return "\n".join(parts)
