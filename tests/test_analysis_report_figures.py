"""The report's figures: the interactive HTML carries the very series of the log (typed arrays
decoded back), every figure is on vehicle time with host time on hover; mode segments and
the timeline sit on vehicle time; comparisons name runs by what differs; the PNGs' helpers
(envelope thinning keeps spikes, distinct colours for many runs)."""

from __future__ import annotations

import base64
import json
import re
from dataclasses import replace

import numpy as np
import pytest
from support.synthetic_log import SynthSpec, write_synthetic_log

from ucfas_mav.analysis import report
from ucfas_mav.analysis.run import analyze

_CALL = re.compile(r'Plotly\.newPlot\("([^"]+)", ')


def _calls(page: str) -> list[tuple[list, dict]]:
    """(data, layout) of every Plotly.newPlot call (JavaScript literals that are JSON plus NaN)."""
    dec = json.JSONDecoder()
    out = []
    for m in _CALL.finditer(page):
        data, end = dec.raw_decode(page, m.end())
        assert page[end:end + 2] == ", "
        layout, _ = dec.raw_decode(page, end + 2)
        out.append((data, layout))
    return out


def _decode(arr: dict) -> np.ndarray:
    assert arr["dtype"] == "f4"
    return np.frombuffer(base64.b64decode(arr["bdata"]), dtype="<f4")


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory):
    tmp = tmp_path_factory.mktemp("figs")
    log = tmp / "run.mcap"
    spec = SynthSpec(preflight_s=0.4, takeoff_s=0.4, track_s=3.2, hold_s=0.4, land_s=0.4, settle_s=1.0,
                     missed=(), near_miss=(), seq_skips={}, other_seq_skips={})
    write_synthetic_log(log, spec)
    return analyze(log, settle_s=1.0), tmp


def test_html_figures_hold_the_log_series(run) -> None:
    a, tmp = run
    files = report.write_report(a, tmp / "report")
    page = files.html.read_text()
    calls = _calls(page)
    assert len(calls) == page.count("Plotly.newPlot(") == 7
    figs = {layout["title"]["text"]: (data, layout) for data, layout in calls}
    data, layout = figs["Tracking responses"]
    flown_north = data[0]
    assert flown_north["name"] == "flown"
    t = _decode(flown_north["x"])
    s = a.series
    np.testing.assert_array_equal(t, s.time_s.astype(np.float32))  # vehicle time, not thinned (short run)
    np.testing.assert_array_equal(_decode(flown_north["y"]), s.position_ned_m[:, 0].astype(np.float32))
    np.testing.assert_array_equal(_decode(flown_north["customdata"]), s.host_s.astype(np.float32))
    assert "host %{customdata" in flown_north["hovertemplate"]
    assert layout["xaxis6"]["title"]["text"] == "vehicle time [s]" and layout["xaxis2"]["matches"] == "x"
    # the errors figure: scaled to the tracking phase
    data, layout = figs[next(k for k in figs if k.startswith("Tracking errors"))]
    lo, hi = layout["yaxis"]["range"]
    err = s.position_ned_m[s.tracking] - s.reference_ned_m[s.tracking]
    assert lo < err.min() and hi > np.linalg.norm(err, axis=1).max()
    assert hi < 2 * max(np.abs(err).max(), np.linalg.norm(err, axis=1).max())
    # the timeline: bars from each segment's vehicle time
    data, layout = figs["Mode, arming and flight-plan phase"]
    bases = {d["name"]: d["base"] for d in data}
    assert bases["phase: track"] == [p.start_time_s for p in a.phases if p.phase == "track"]
    assert {"mode: OFFBOARD", "armed: armed", "armed: disarmed"} <= set(bases)


def test_mode_segments_on_vehicle_time(run) -> None:
    a, _ = run
    s = a.series
    for m in a.modes:
        assert m.start_time_s == pytest.approx(float(s.vehicle_time_of(m.start_host_s)))
        assert m.start_time_s <= m.end_time_s
    assert a.modes[-1].end_host_s == pytest.approx(a.duration_s)  # the last one lasts to the end of the log
    # the mapping is the steps' own pairs where there are steps
    k = len(s) // 2
    assert float(s.vehicle_time_of(s.state_host_s[k])) == pytest.approx(s.time_s[k])
    assert float(s.host_time_of(s.time_s[k])) == pytest.approx(s.state_host_s[k])


def test_run_labels_name_what_differs(run) -> None:
    a, _ = run
    md = dict(a.metadata)
    runs = []
    for traj, mode in (("spiral", "thrust-torque"), ("circle", "thrust-torque"), ("circle", "rates-thrust")):
        m = dict(md, trajectory=json.dumps({"name": traj}), output_mode=mode)
        runs.append(replace(a, metadata=m, path=a.path.with_name(f"{traj}-{mode}.mcap")))
    labels, differ = report.run_labels(runs)
    assert differ == ["trajectory", "output"]
    assert labels == ["spiral, thrust-torque", "circle, thrust-torque", "circle, rates-thrust"]
    labels, _ = report.run_labels([runs[0], runs[0]])  # identical runs: their logs tell them apart
    assert labels[0] != labels[1]
    table = report.summary_table(runs)
    assert "differ in: trajectory, output" in table
    assert max(len(line) for line in table.splitlines()[4:]) < 110


def test_envelope_keeps_spikes_and_colours_stay_distinct() -> None:
    y = np.zeros(100_000)
    y[54_321] = 5.0
    y[77_777] = -3.0
    k = report.envelope(y, buckets=500)
    assert k.size < 2000 and 54_321 in k and 77_777 in k and k[0] == 0 and k[-1] == y.size - 1
    for n in (3, 12, 25):
        styles = report.run_colors(n)
        assert len(set(styles)) == n
