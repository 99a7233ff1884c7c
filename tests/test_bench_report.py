"""Benchmark plumbing: metrics on a synthetic case, table, JSON, plot, parallel runs, failures."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

import ucfas_mav.bench as bench
from ucfas_mav.bench import (
    BenchCase,
    BenchError,
    BenchResult,
    build_cases,
    format_table,
    make_reference,
    peak_tilt_deg,
    plot_rms,
    recovery_time_s,
    results_to_json,
    run_bench,
    run_case,
)
from ucfas_mav.core.metrics import tracking_metrics
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.simulation import Scenario

PARAMS = VehicleParams.paper()


def _synthetic_result(controller: str = "ucfas", reference: str = "spiral", amplitude: float = 0.02):
    """A run whose error is known: amplitude * sin(2 pi t) north, yaw error 0.1 rad, 2 s saturated."""
    t = np.arange(0.0, 20.0, 0.004)
    ref = np.zeros((t.size, 3))
    pos = ref.copy()
    pos[:, 0] = amplitude * np.sin(2 * np.pi * t)
    yaw_ref = np.zeros(t.size)
    yaw = yaw_ref + 0.1
    sat = (t >= 1.0) & (t < 3.0)
    thrust = np.full(t.size, 6.0)
    torque = np.tile([0.003, 0.0, 0.004], (t.size, 1))
    m = tracking_metrics(
        t, pos, ref, yaw, yaw_ref, saturated=sat, thrust_n=thrust, torque_frd_nm=torque, settle_s=10.0
    )
    case = BenchCase(controller, reference, PARAMS)
    err = np.abs(pos[:, 0])
    return BenchResult(
        case,
        m,
        peak_position_error_m=float(np.max(err)),
        diverged=False,
        recovery_s=recovery_time_s(t, err, 0.1),
        max_tilt_deg=peak_tilt_deg([(0.1, -0.2, 3.0)]),
    )


def test_metrics_on_a_synthetic_case_and_their_presentation() -> None:
    r = _synthetic_result()
    m = r.metrics
    assert m.position_rms_m == pytest.approx(0.02 / math.sqrt(2), rel=1e-3)
    assert m.position_max_m == pytest.approx(0.02, rel=1e-3)
    assert m.yaw_rms_rad == pytest.approx(0.1) and m.yaw_max_rad == pytest.approx(0.1)
    assert m.saturated_s == pytest.approx(2.0, abs=0.005)
    assert m.effort_thrust_n_rms == pytest.approx(6.0)
    assert m.effort_torque_nm_rms == pytest.approx(0.005)
    table = format_table([r, _synthetic_result("cascade", "circle", 0.5)])
    lines = table.splitlines()
    assert lines[0].split()[:2] == ["controller", "reference"]
    assert len({len(line) for line in lines[:2]}) == 1  # header and rule aligned
    row = lines[2].split()
    assert row[:2] == ["ucfas", "spiral"]
    assert row[2] == "0.0141" and row[3] == "0.02" and row[5] == "0.02"
    assert row[4] == "-"  # no ground truth in process (the simulated state is the truth)
    assert row[6] == "0.00" and row[7] == "12.8"  # never above 10 cm; acos(cos 0.1 cos 0.2)
    assert row[8] == "5.73" and row[10] == "2.00"
    assert row[-1] == "ok"
    assert lines[3].split()[:3] == ["cascade", "circle", "0.354"]
    # Columns line up: every value ends where its header ends (right-aligned numbers).
    end = lines[0].index("rms [m]") + len("rms [m]")
    assert lines[2][end - 1] != " " and lines[3][end - 1] != " "
    doc = json.loads(results_to_json([r], note="synthetic"))
    assert doc["note"] == "synthetic" and doc["setup"]["params"]["mass_kg"] == PARAMS.mass_kg
    entry = doc["results"][0]
    assert entry["metrics"]["position_rms_m"] == m.position_rms_m
    assert entry["status"] == "ok" and entry["controller"] == "ucfas"


def test_recovery_time_and_tilt() -> None:
    t = [0.0, 0.5, 1.0, 1.5, 2.0]
    assert recovery_time_s(t, [3.0, 0.5, 0.05, 0.2, 0.01], 0.1) == 2.0  # back above at 1.5 s
    assert recovery_time_s(t, [3.0, 0.5, 0.05, 0.02, 0.01], 0.1) == 1.0
    assert recovery_time_s(t, [0.0] * 5, 0.1) == 0.0
    assert math.isnan(recovery_time_s(t, [3.0, 0.0, 0.0, 0.0, 0.5], 0.1))
    assert math.isnan(recovery_time_s(t, [0.0, 0.0, 0.0, 0.0, math.nan], 0.1))
    assert peak_tilt_deg([(0.0, 0.0, 2.0)]) == 0.0
    assert peak_tilt_deg([(0.0, 0.0, 0.0), (math.radians(30), 0.0, 1.0)]) == pytest.approx(30.0)
    assert peak_tilt_deg([(math.pi, 0.0, 0.0)]) == pytest.approx(180.0)  # upside down
    assert peak_tilt_deg([(0.3, 0.4, 0.0)]) == pytest.approx(
        math.degrees(math.acos(math.cos(0.3) * math.cos(0.4)))
    )


def test_failed_and_diverged_runs_are_reported_not_raised(tmp_path, monkeypatch) -> None:
    def broken(name: str, duration_s: float):
        raise RuntimeError("reference exploded")

    monkeypatch.setattr(bench, "make_reference", broken)
    failed = run_case(BenchCase("ucfas", "spiral", PARAMS, duration_s=1.0))
    monkeypatch.undo()
    assert failed.status == "error" and "reference exploded" in failed.error and failed.metrics is None
    diverged = run_case(BenchCase("ucfas", "spiral", PARAMS, Scenario(latency_steps=20), duration_s=10.0))
    assert diverged.status == "diverged" and diverged.metrics is not None
    ok = _synthetic_result()
    table = format_table([ok, failed, diverged])
    assert "error: RuntimeError: reference exploded" in table
    assert "DIVERGED at" in table and "position error" in table
    doc = json.loads(results_to_json([ok, failed, diverged]))  # strict JSON: NaN became null
    assert doc["results"][1]["metrics"] is None and doc["results"][1]["peak_position_error_m"] is None
    assert doc["results"][2]["diverged"] is True
    png = plot_rms([ok, failed, diverged], tmp_path / "sub" / "rms.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_parallel_runs_equal_serial_runs_in_case_order() -> None:
    cases = build_cases(
        ["ucfas", "geometric"], ["spiral", "figure8"], PARAMS, Scenario(), duration_s=2.0, settle_s=1.0
    )
    assert [(c.controller, c.reference) for c in cases] == [
        ("ucfas", "spiral"),
        ("ucfas", "figure8"),
        ("geometric", "spiral"),
        ("geometric", "figure8"),
    ]
    seen = []
    serial = run_bench(cases, jobs=1, progress=lambda r, done, total: seen.append((done, total)))
    parallel = run_bench(cases, jobs=2)
    assert seen == [(1, 4), (2, 4), (3, 4), (4, 4)]
    for a, b in zip(serial, parallel):
        assert a.case == b.case and a.metrics == b.metrics


def _die(case: BenchCase) -> BenchResult:
    os._exit(3)  # a worker process that dies (segfault, OOM kill) mid-run


def test_a_dead_worker_process_becomes_an_error_result(monkeypatch) -> None:
    monkeypatch.setattr(bench, "run_case", _die)
    cases = build_cases(["ucfas"], ["spiral", "circle"], PARAMS, Scenario(), duration_s=1.0)
    results = run_bench(cases, jobs=2)
    assert [r.status for r in results] == ["error", "error"]
    assert all("worker process failed" in r.error for r in results)
    assert [r.case for r in results] == cases


def test_build_cases_rejects_bad_input() -> None:
    with pytest.raises(BenchError, match="unknown controller"):
        build_cases(["pid"], ["spiral"], PARAMS, Scenario())
    with pytest.raises(BenchError, match="unknown reference"):
        build_cases(["ucfas"], ["square"], PARAMS, Scenario())
    with pytest.raises(BenchError):
        build_cases(["ucfas"], ["spiral"], PARAMS, Scenario(), duration_s=0.0)
    with pytest.raises(BenchError):
        build_cases(["ucfas"], ["spiral"], PARAMS, Scenario(), duration_s=0.001)
    with pytest.raises(BenchError):
        run_bench([], jobs=0)


@pytest.mark.parametrize("name", bench.REFERENCE_NAMES)
def test_references_span_the_run_and_start_in_the_air(name: str) -> None:
    traj, extra = make_reference(name, 30.0)
    assert traj.duration_s == pytest.approx(30.0)
    samples = [traj.sample(t) for t in np.linspace(0.0, 30.0, 61)]
    z = [s.position_ned_m[2] for s in samples]
    assert samples[0].position_ned_m[2] <= -1.5 + 1e-12 and max(z) < 0.0  # airborne throughout
    travel = max(np.linalg.norm(np.subtract(s.position_ned_m, samples[0].position_ned_m)) for s in samples)
    assert travel > 1.0  # the reference moves over the whole run
    assert bool(extra) == (name == "large-error")
