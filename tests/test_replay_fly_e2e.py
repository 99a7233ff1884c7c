"""End to end: a real ``ucfas-mav fly`` on the bundled lockstep vehicle, then the log tools
and ``replay --verify`` on its log, as a user would run them (slow: a 3 s flight)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from ucfas_mav.log.reader import open_log

REPO = Path(__file__).resolve().parent.parent


def _run(*argv: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ucfas_mav", *argv], capture_output=True, text=True, timeout=timeout, cwd=REPO
    )


@pytest.mark.slow
def test_fly_log_validates_and_replays_bit_identical(tmp_path: Path) -> None:
    logs = tmp_path / "logs"
    fly = _run("fly", "--trajectory", "hover", "--duration", "3", "--logs", str(logs), "--quiet")
    assert fly.returncode == 0, fly.stderr
    (log_path,) = logs.glob("*_sim.mcap")
    with open_log(log_path) as log:
        assert log.finished
        topics = set(log.topics)
        steps = sum(1 for _ in log.iter_steps())
        assert log.run is not None and log.run.controller_class == "ucfas_mav.control.ucfas:UCFASController"
    assert {
        "/mavlink/raw",
        "/mavlink/rx/ATTITUDE",
        "/mavlink/tx/SET_ACTUATOR_CONTROL_TARGET",
        "/ucfas/step",
    } <= topics
    assert {
        "/foxglove/tf",
        "/foxglove/path_flown",
        "/foxglove/path_reference",
        "/foxglove/setpoint",
    } <= topics

    validate = _run("log", "validate", str(log_path))
    assert validate.returncode == 0, validate.stdout + validate.stderr
    replay = _run("replay", str(log_path), "--verify")
    assert replay.returncode == 0, replay.stdout + replay.stderr
    compared = int(replay.stdout.split()[0])
    assert "bit-identical" in replay.stdout and 0.8 * steps < compared <= steps
    info = _run("log", "info", str(log_path), "--json")
    assert info.returncode == 0 and '"finished": true' in info.stdout
