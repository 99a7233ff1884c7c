"""``ucfas-mav simulate`` as a user runs it: a real subprocess, JSON on stdout, PNG files on disk."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def simulate(*args: str, cwd: Path, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    proc = subprocess.Popen(
        [sys.executable, "-m", "ucfas_mav", "simulate", *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "MPLBACKEND": "Agg"},
    )
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)


def assert_user_error(proc: subprocess.CompletedProcess[str], code: int, fragment: str) -> None:
    assert proc.returncode == code, proc.stderr
    # the pre-flight check's warning (a start outside the region of attraction) may come first
    lines = [ln for ln in proc.stderr.strip().splitlines() if not ln.startswith("pre-flight warning")]
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("error: ") and fragment in lines[0], lines[0]
    assert "Traceback" not in proc.stderr


def test_json_run_writes_the_paper_figures_to_the_default_directory(tmp_path: Path) -> None:
    proc = simulate("--json", "--duration", "12", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    for key in ("position_rms_m", "position_max_m", "yaw_rms_rad", "saturated_s", "settle_s", "figures"):
        assert key in data
    assert data["position_rms_m"] < 1e-6 and data["position_max_m"] < 2e-6
    assert data["settle_s"] == 10.0 and data["saturated_s"] == 0.0
    assert data["steps"] == 3000 and data["rate_hz"] == 250.0 and data["trajectory"] == "spiral"
    assert data["divergence"] is False
    assert data["controller"]["kinematics"] == "zyx"
    assert data["vehicle"]["mass_kg"] == 0.625
    assert data["figures"] == {
        "trajectory_3d": "logs/sim/spiral_3d.png",
        "responses": "logs/sim/spiral_responses.png",
        "errors": "logs/sim/spiral_errors.png",
        "commands": "logs/sim/spiral_commands.png",
    }
    for path in data["figures"].values():
        p = tmp_path / path
        assert p.stat().st_size > 10_000
        assert p.read_bytes()[:8] == PNG_MAGIC


def test_human_summary(tmp_path: Path) -> None:
    out = tmp_path / "figs"
    proc = simulate("--duration", "12", "--settle", "5", "--no-plots", "--out", str(out), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "ucfas-mav simulate: spiral, 12.000 s at 250 Hz (3000 steps" in proc.stdout
    assert "position error after 5 s: rms" in proc.stdout
    assert "saturated: 0.000 s" in proc.stdout
    assert "figure" not in proc.stdout and not out.exists()


def test_no_plots_as_printed_is_worse(tmp_path: Path) -> None:
    proc = simulate("--json", "--no-plots", "--duration", "20", "--kinematics", "as-printed", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["figures"] == {}
    assert not (tmp_path / "logs").exists()
    assert data["kinematics"] == "as-printed" and data["position_rms_m"] > 1e-4


def test_config_scenario_and_trajectory_options(tmp_path: Path) -> None:
    from ucfas_mav.core.params import VehicleParams

    cfg = tmp_path / "vehicle.toml"
    VehicleParams.paper().with_(mass_kg=0.8, thrust_min_n=0.0, thrust_max_n=20.0).save_toml(cfg)
    scen = tmp_path / "scenario.toml"
    scen.write_text("[scenario]\nmass_scale = 1.1\nstart = 'reference'\n")
    opts = json.dumps({"waypoints_ned_m": [[0, 0, -1], [2, 1, -2], [3, 0, -1.5]], "average_speed_mps": 0.5})
    proc = simulate(
        "--json",
        "--no-plots",
        "--config",
        str(cfg),
        "--scenario",
        str(scen),
        "--trajectory",
        "minsnap",
        "--trajectory-options",
        opts,
        "--rate",
        "200",
        "--settle",
        "2",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["vehicle"]["mass_kg"] == 0.8 and data["vehicle"]["thrust_max_n"] == 20.0
    assert data["scenario"]["mass_scale"] == 1.1 and data["scenario"]["start"] == "reference"
    assert data["trajectory_spec"]["type"] == "minsnap"
    assert data["rate_hz"] == 200.0 and data["steps"] == round(data["trajectory_spec"]["duration_s"] * 200)
    # a 10 % heavier plant without integral action sags: error far above the ideal run's
    assert 1e-3 < data["position_rms_m"] < 1.0


def test_integral_action_removes_the_mismatch_error(tmp_path: Path) -> None:
    scen = tmp_path / "heavy.toml"
    scen.write_text("mass_scale = 1.1\nthrust_scale = 0.95\n")
    common = ("--json", "--no-plots", "--duration", "14", "--scenario", str(scen))
    plain = json.loads(simulate(*common, cwd=tmp_path).stdout)
    proc = simulate(*common, "--integral", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    with_i = json.loads(proc.stdout)
    assert with_i["controller"]["integral"] is not None and plain["controller"]["integral"] is None
    assert plain["position_rms_m"] > 0.05  # sags by about g (1.1 / 0.95 - 1) / 20 = 0.077 m
    assert with_i["position_rms_m"] < 1e-3


def test_record_writes_an_mcap_log_the_log_tools_read(tmp_path: Path) -> None:
    from ucfas_mav.log.reader import open_log

    log = tmp_path / "run.mcap"
    proc = simulate("--json", "--no-plots", "--duration", "2", "--record", str(log), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["record"] == str(log) and data["record_dropped"] == 0
    lf = open_log(log)
    steps = list(lf.iter_steps())
    assert len(steps) == data["steps"] == 500
    assert steps[0].state.time_s == 0.0 and steps[-1].state.time_s == pytest.approx(1.996)
    assert (steps[1].setpoint_sent_ns - steps[0].setpoint_sent_ns) == 4_000_000  # simulated clock
    assert type(steps[-1].output.diagnostics).__name__ == "UCFASDiagnostics"
    again = simulate("--no-plots", "--duration", "2", "--record", str(log), cwd=tmp_path)
    assert_user_error(again, 2, "cannot record to")


def test_divergence_exits_1_with_the_result(tmp_path: Path) -> None:
    proc = simulate("--json", "--no-plots", "--rate", "5", "--duration", "10", cwd=tmp_path)
    assert proc.returncode == 1
    data = json.loads(proc.stdout)
    assert data["divergence"] is True and "position error" in data["divergence_reason"]
    assert proc.stderr.split("\n")[-2].startswith("error: the flight diverged at t = ")


BAD_INPUT = [
    (["--config", "missing.toml"], "no such parameter file"),
    (["--config", "{bad}"], "not valid TOML"),
    (["--trajectory-options", "{not json"], "not valid JSON"),
    (["--trajectory-options", "[1, 2]"], "expected a JSON object"),
    (["--trajectory-options", '{"radius": 1}'], "unknown option(s) radius"),
    (["--trajectory", "minsnap"], "needs waypoints_ned_m"),
    (["--trajectory-options", "@nope.json"], "cannot read trajectory options"),
    (["--scenario", "{scen}"], "unknown scenario field(s) bogus"),
    (["--scenario", "{scen_bad}"], "mass_scale must be > 0"),
    (["--duration", "-1"], "--duration must be a positive number"),
    (["--duration", "nan"], "--duration must be a positive number"),
    (["--rate", "0"], "--rate must be a positive number"),
    (["--substeps", "0"], "--substeps must be >= 1"),
    (["--settle", "-2"], "--settle must be >= 0"),
    (["--duration", "0.001"], "shorter than one control period"),
    (["--integral", "1.0"], "--integral: integral pole must be negative"),
]


def _bad_files(tmp_path: Path) -> dict[str, str]:
    (tmp_path / "bad.toml").write_text("mass_kg = [unclosed\n")
    (tmp_path / "scen.toml").write_text("bogus = 1\n")
    (tmp_path / "scen_bad.toml").write_text("mass_scale = -1.0\n")
    return {
        "{bad}": str(tmp_path / "bad.toml"),
        "{scen}": str(tmp_path / "scen.toml"),
        "{scen_bad}": str(tmp_path / "scen_bad.toml"),
    }


@pytest.mark.parametrize(("args", "fragment"), BAD_INPUT)
def test_bad_input_is_one_error_line(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    args: list[str],
    fragment: str,
) -> None:
    """The whole matrix in process (same entry point as the console script), to stay fast."""
    from ucfas_mav.cli import main

    subs = _bad_files(tmp_path)
    monkeypatch.chdir(tmp_path)
    code = main(["simulate", "--no-plots", *[subs.get(a, a) for a in args]])
    cap = capsys.readouterr()
    assert_user_error(subprocess.CompletedProcess([], code, cap.out, cap.err), 2, fragment)


@pytest.mark.parametrize(("args", "fragment"), [BAD_INPUT[1]])
def test_bad_input_in_a_subprocess(tmp_path: Path, args: list[str], fragment: str) -> None:
    subs = _bad_files(tmp_path)
    assert_user_error(simulate("--no-plots", *[subs.get(a, a) for a in args], cwd=tmp_path), 2, fragment)


def test_unwritable_output_directory_is_reported(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    proc = simulate("--duration", "1", "--out", str(blocker / "sub"), cwd=tmp_path)
    assert_user_error(proc, 2, "cannot create output directory")


@pytest.mark.slow
def test_default_run_is_the_paper_experiment(tmp_path: Path) -> None:
    proc = simulate("--json", cwd=tmp_path, timeout=300)
    assert proc.returncode == 0, proc.stderr
    data = json.loads(proc.stdout)
    assert data["steps"] == 25_000 and data["duration_s"] == 100.0
    assert data["position_rms_m"] < 1e-6 and data["saturated_s"] == 0.0
    assert data["trajectory_spec"]["radius_m"] == 3.0
    assert all(Path(tmp_path, p).exists() for p in data["figures"].values())
