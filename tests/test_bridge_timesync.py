"""The link round trip measured with TIMESYNC, beside the bridge's own latency."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow


def test_timesync_round_trip_shows_the_network_delay(tmp_path: Path) -> None:
    """20 ms each way on the bundled vehicle's link: about 40 ms round trip, while the
    state-to-setpoint latency inside the bridge stays well under a millisecond or so."""
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "ucfas_mav",
            "fly",
            "--realtime",
            "--link-latency-ms",
            "20",
            "--duration",
            "3",
            "--json",
            "--no-record",
        ],
        capture_output=True,
        text=True,
        timeout=180,
        cwd=tmp_path,
    )
    out = json.loads(proc.stdout)
    assert proc.returncode == 0, proc.stderr
    assert out["link_rtt_samples"] >= 5
    assert 40.0 <= out["link_rtt_p50_ms"] < 55.0, out["link_rtt_p50_ms"]
    assert out["latency_p50_ms"] < 5.0
