"""A run that ends after its log opened but before the bridge's loop (connecting, identifying,
reading parameters): Ctrl-C, SIGTERM, a vehicle that goes silent, no vehicle at all.

``ucfas-mav fly --connect`` runs as a subprocess against a scripted PX4 on real UDP that sends
its heartbeat and never answers a parameter read, so the run waits in the parameter protocol
when the signal comes. The finished log must say what ended the run (never an empty outcome,
never "flight complete") with the exit code the command returned."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from support.fake_vehicle import FakeVehicle
from support.ports import PYTHON, REPO, free_udp_port

from ucfas_mav.log.reader import open_log

ENV = {**os.environ, "MAVLINK20": "1", "PYTHONPATH": str(REPO)}
CONFIG = (
    "mass_kg = 0.625\ngravity_mps2 = 9.8\ninertia_kgm2 = [0.0019005, 0.0019536, 0.0036894]\n"
    "thrust_min_n = 0.0\nthrust_max_n = 12.25\ntorque_max_nm = [0.5, 0.5, 0.5]\n"
)


class _NoParameters(FakeVehicle):
    """A PX4 that sends its heartbeat and answers commands but never a parameter read."""

    def __init__(self, client_port: int, *, silent_after_identify: bool = False) -> None:
        self.param_requests = 0
        self.silent_after_identify = silent_after_identify
        super().__init__(client_port, bundled=False)

    def _heartbeat(self) -> None:
        if not (self.silent_after_identify and self.param_requests):
            super()._heartbeat()

    def _handle(self, m: object) -> None:
        if m.get_type() == "PARAM_REQUEST_READ":  # type: ignore[attr-defined]
            self.param_requests += 1
            return
        if not (self.silent_after_identify and self.param_requests):
            super()._handle(m)


def _fly(tmp_path: Path, port: int, *extra: str) -> subprocess.Popen[str]:
    cfg = tmp_path / "vehicle.toml"
    cfg.write_text(CONFIG)
    cmd = [
        PYTHON, "-m", "ucfas_mav", "fly", "--connect", f"udpin:127.0.0.1:{port}", "--autopilot", "px4",
        "--config", str(cfg), "--trajectory", "hover", "--duration", "5", "--json",
        "--logs", str(tmp_path / "logs"), *extra,
    ]
    return subprocess.Popen(cmd, cwd=tmp_path, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)


def _outcome(log_path: str) -> tuple[dict[str, str], bool]:
    with open_log(log_path) as log:
        return log.metadata["run"], log.finished


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_while_reading_parameters_is_recorded(tmp_path: Path, sig: signal.Signals) -> None:
    port = free_udp_port()
    fake = _NoParameters(port)
    proc = _fly(tmp_path, port)
    try:
        deadline = time.monotonic() + 60.0
        while fake.param_requests == 0 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert fake.param_requests, "the run never reached the parameter read"
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        fake.close()
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    res = json.loads(out)
    assert res["exit_code"] == 130 and res["message"].startswith("interrupted")
    run, finished = _outcome(res["log"])
    assert finished
    assert run["exit_code"] == "130"
    assert run["outcome"].startswith("interrupted") and "before" in run["outcome"]
    assert run["outcome"] == res["message"]


def test_vehicle_silent_after_identify_is_recorded(tmp_path: Path) -> None:
    """Heard, identified, then nothing more: exit 1, the log says why."""
    port = free_udp_port()
    fake = _NoParameters(port, silent_after_identify=True)
    proc = _fly(tmp_path, port)
    try:
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
        fake.close()
    assert proc.returncode == 1, err
    res = json.loads(out)
    assert res["exit_code"] == 1 and res["message"]
    run, finished = _outcome(res["log"])
    assert finished
    assert run["exit_code"] == "1"
    assert run["outcome"] == res["message"] and "flight complete" not in run["outcome"]


def test_no_vehicle_leaves_no_empty_log(tmp_path: Path) -> None:
    """Nobody on the port: exit 1 with the reason; no log of nothing is left behind, and a log
    left behind would have to say why."""
    port = free_udp_port()
    proc = _fly(tmp_path, port, "--heartbeat-timeout", "1")
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 1, err
    res = json.loads(out)
    assert res["exit_code"] == 1 and "heartbeat" in res["message"].lower()
    assert f"error: {res['message']}" in err
    logs = sorted((tmp_path / "logs").glob("*.mcap")) if (tmp_path / "logs").exists() else []
    for path in logs:
        run, _ = _outcome(str(path))
        assert run.get("outcome") and "flight complete" not in run["outcome"]
    assert res["log"] is None or res["log"] in {str(p) for p in logs}
