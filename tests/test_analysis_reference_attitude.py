"""``ucfas-mav analyze`` tracking figure shows the roll/pitch references (as simulate does),
from the logged reference acceleration; fast and JSON step decoding agree on that column."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ucfas_mav.analysis import report
from ucfas_mav.analysis import run as analysis
from ucfas_mav.log.reader import open_log

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 12 s paper-spiral run recorded by ``ucfas-mav simulate --record`` (a real subprocess)."""
    path = tmp_path_factory.mktemp("reference-attitude") / "spiral.mcap"
    out = subprocess.run(
        [sys.executable, "-m", "ucfas_mav", "simulate", "--duration", "12", "--no-plots", "--json",
         "--record", str(path)],
        capture_output=True, text=True, cwd=REPO, timeout=120,
    )
    assert out.returncode == 0, out.stderr
    return path


def test_reference_acceleration_column_fast_equals_json(
    sim_log: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    fast = analysis.analyze(sim_log, settle_s=5.0)
    logged = np.array([s.reference.acceleration_ned_mps2 for s in open_log(sim_log).iter_steps()])
    np.testing.assert_array_equal(fast.series.reference_acceleration_ned_mps2, logged)
    monkeypatch.setattr(analysis, "FAST_PATHS", False)
    slow = analysis.analyze(sim_log, settle_s=5.0)
    np.testing.assert_array_equal(slow.series.reference_acceleration_ned_mps2, logged)


def test_reference_roll_pitch_is_what_the_vehicle_flies(sim_log: Path) -> None:
    a = analysis.analyze(sim_log, settle_s=5.0)
    s = a.series
    g = report._gravity_mps2(a)
    assert g == 9.8
    rp = report.reference_roll_pitch(s.reference_acceleration_ned_mps2, s.reference_yaw_rad, g)
    late = s.time_s > 5.0
    # the spiral is tracked to ~1e-7 m: the flown roll and pitch are the flat-output attitude
    np.testing.assert_allclose(rp[late], s.euler_rad[late, :2], atol=1e-5)
    # and not trivially: the spiral needs about 1.7 degrees of pitch and some roll
    assert np.abs(rp[late, 1]).max() > math.radians(1.5)
    assert np.abs(rp[late, 0]).max() > math.radians(1.0)
    # a reference asking for free fall or a non-finite value gives NaN, not an error
    bad = report.reference_roll_pitch(np.array([[0.0, 0.0, 9.8], [np.nan, 0.0, 0.0]]), np.zeros(2), 9.8)
    assert np.isnan(bad).all()


def test_tracking_figure_draws_roll_and_pitch_references(sim_log: Path, tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    import ucfas_mav.analysis.plots as plots

    seen: dict[str, np.ndarray] = {}
    real = plots.plot_tracking_responses

    def spy(*args: object, **kwargs: object) -> Path:
        seen["ref_euler"] = np.asarray(args[4])
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(plots, "plot_tracking_responses", spy)
    a = analysis.analyze(sim_log, settle_s=5.0)
    out = report.write_tracking(a, tmp_path / "tracking.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    ref = seen["ref_euler"]
    assert np.isfinite(ref).all() and np.abs(ref[:, 1]).max() > math.radians(1.5)


def test_summary_of_a_log_without_steps_has_no_minus_zero(tmp_path: Path) -> None:
    """A vehicle-side log (no /ucfas/step): the saturation row reads '- in track, 0.000 s all
    steps', not '-0.000 s all steps' (a dash glued to the number)."""
    from support.synthetic_log import SynthSpec, write_synthetic_log

    log = tmp_path / "vehicle.mcap"
    write_synthetic_log(log, SynthSpec(preflight_s=0.2, takeoff_s=0.2, track_s=1.2, hold_s=0.2, land_s=0.4,
                                       settle_s=0.4, missed=(), near_miss=(), seq_skips={},
                                       other_seq_skips={}, vehicle_side=True))
    table = report.summary_table([analysis.analyze(log, settle_s=0.4)])
    row = next(line for line in table.splitlines() if line.startswith("saturated"))
    assert row.split(None, 1)[1] == "- in track, 0.000 s all steps", row
