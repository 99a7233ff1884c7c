"""sim-vehicle CLI errors found by running it as a user (no traceback, clear one-line error)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def test_bad_stats_json_and_remote_host_are_clear_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from sim_vehicle.cli import main

    for args, start in (
        (["--stats-json", str(tmp_path / "no" / "s.json")], "error: --stats-json: no such directory"),
        (["--stats-json", str(tmp_path)], "error: --stats-json: "),
        (["--remote-host", "no-such-host.invalid"], "error: --remote-host: cannot resolve"),
    ):
        assert main(["--bind-host", "127.0.0.1", "--bind-port", "0", *args]) == 2, args
        err = capsys.readouterr().err
        assert err.startswith(start) and "Traceback" not in err and err.count("\n") == 1, err


def _run_until_listening(stats: Path) -> subprocess.Popen[str]:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen(
        [sys.executable, "-m", "sim_vehicle", "--quiet", "--bind-host", "127.0.0.1", "--bind-port", "0",
         "--stats-json", str(stats)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )
    assert proc.stdout is not None
    assert "listening on" in proc.stdout.readline()
    return proc


def test_stats_json_written_on_sigterm_and_unwritable_at_exit_is_an_error(tmp_path: Path) -> None:
    good = tmp_path / "stats.json"
    gone_dir = tmp_path / "gone"
    gone_dir.mkdir()
    for stats, want_rc in ((good, 0), (gone_dir / "stats.json", 1)):
        proc = _run_until_listening(stats)
        try:
            time.sleep(0.3)
            if want_rc == 1:
                gone_dir.rmdir()  # the directory vanishes while the vehicle runs
            proc.send_signal(signal.SIGTERM)
            _, err = proc.communicate(timeout=15)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
        assert proc.returncode == want_rc, err
        assert "Traceback" not in err, err
        if want_rc == 0:
            data = json.loads(good.read_text())
            assert "counters" in data and data["counters"]["malformed"] == 0
        else:
            assert err.strip().startswith("error: cannot write --stats-json"), err
