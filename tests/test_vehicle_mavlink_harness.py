"""The vehicle MAVLink harness itself (``tests/support/vehicle_process.py``): the process starts,
prints its one parseable line and stops cleanly."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")
from conftest import REPO


# ---------------------------------------------------------------------------- tests
def test_listen_line_and_clean_sigint_exit(vehicle, tmp_path: Path) -> None:
    proc, client = vehicle()
    assert proc.listen_line.endswith(f"sending to 127.0.0.1:{proc.remote_port}")
    client.hello()
    assert proc.stop(sig=signal.SIGINT) == 0
    st = proc.stats()
    assert st["counters"]["rx_messages"] >= 1
    assert st["state_finite"] is True


def test_sigterm_exit_zero_and_counters_statustext(vehicle) -> None:
    proc, client = vehicle()
    client.hello()
    proc.proc.send_signal(signal.SIGTERM)
    texts = []
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline and proc.alive():
        m = client.recv(0.1)
        if m is not None and m.get_type() == "STATUSTEXT":
            texts.append(m.text)
    client.collect(0.2)
    texts += [m.text for m in client.log if m.get_type() == "STATUSTEXT" and m.text not in texts]
    assert proc.stop() == 0
    assert any(t.startswith("sim-vehicle: malformed") for t in texts), texts


def test_help_and_bad_arguments_are_clear_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    out = subprocess.run(
        [sys.executable, "-m", "sim_vehicle", "--help"], capture_output=True, text=True, env=env, timeout=30
    )
    assert out.returncode == 0 and "--lockstep" in out.stdout and "--signing-key" in out.stdout
    from sim_vehicle.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text("mass_kg = -1\n")
    busy = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    busy.bind(("127.0.0.1", 0))
    port = busy.getsockname()[1]
    try:
        for args, start in (
            (["--config", str(bad)], "error: "),
            (["--config", str(tmp_path / "missing.toml")], "error: no such vehicle config file"),
            (["--profile", "nope"], "error: unknown vehicle profile"),
            (["--signing-key", str(bad)], "error: signing key"),
            (["--physics-rate", "1"], "error: --physics-rate"),
            (["--seed", "-3"], "error: --seed"),
            (
                ["--bind-host", "127.0.0.1", "--bind-port", str(port)],
                f"error: cannot open udp 127.0.0.1:{port}",
            ),
        ):
            assert main(["--bind-port", "0", *args]) == 2, args
            err = capsys.readouterr().err
            assert err.startswith(start) and "Traceback" not in err and err.count("\n") == 1, err
    finally:
        busy.close()
