"""``analyze BRIDGE.mcap --vehicle-log FILE`` end to end: the bundled vehicle recording its own
side of the link (``sim-vehicle --lockstep --record``), ``fly --connect`` flying a circle with
body-rate setpoints, the vehicle's record exported as a tlog (``log export --tlog``), then
``analyze --vehicle-log`` on the tlog and on the record itself, all as separate processes.

Known truth in lockstep: the vehicle waits for the setpoint answering the state at t, flies it
from t to t + one period and reports it in use (ATTITUDE_TARGET) at t + one period; so every
setpoint it reports during the flight is one the bridge sent, bit for bit, one period after
its state (zero where identical setpoints repeat: the newest is matched), and what it used
equals what was sent one period earlier.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from support.recorded_flight import recorded_flight
from support.recorded_flight import run_cli as _run

PERIOD_MS = 4.0  # 250 Hz lockstep


@pytest.mark.slow
def test_vehicle_log_join_of_a_bundled_vehicle_flight(tmp_path: Path) -> None:
    bridge, record = recorded_flight(tmp_path)
    export = _run("log", "export", str(record), "--tlog", "vehicle.tlog", cwd=tmp_path)
    assert export.returncode == 0, export.stderr

    for vehicle_log, fmt, plots in ((tmp_path / "vehicle.tlog", "tlog", True), (record, "mcap", False)):
        out = tmp_path / f"report_{fmt}"
        r = _run("analyze", str(bridge), "--vehicle-log", str(vehicle_log), "--out", str(out), "--json",
                 *([] if plots else ["--no-plots"]), cwd=tmp_path)
        assert r.returncode == 0, r.stderr
        joined = json.loads(r.stdout)["vehicle_log"]
        assert joined["format"] == fmt and joined["used_source"] == "ATTITUDE_TARGET"
        assert joined == json.loads((out / "vehicle_log.json").read_text())
        assert (out / "vehicle_log.png").is_file() == plots
        # ATTITUDE_TARGET at 10 Hz over a flight of about 13 s: every one is a setpoint the bridge sent
        assert joined["used_in_overlap"] > 80
        assert joined["matched"] == joined["used_in_overlap"] and joined["unmatched_in_overlap"] == 0
        assert joined["latency_ms_p50"] == pytest.approx(PERIOD_MS) == joined["latency_ms_max"]
        assert joined["latency_ms_min"] in (0.0, pytest.approx(PERIOD_MS))
        # used minus sent one period earlier: zero but where repeated setpoints made the match ambiguous
        assert max(joined["error_rates_max_radps"]) < 1e-5
        assert max(joined["response_rms_radps"]) < 0.05  # the vehicle's rate loop follows
        assert 0.0 < joined["bridge_latency_ms_p50"] < 50.0

    # a real ArduCopter tlog of another flight, without ATTITUDE_TARGET: nothing to join, said so
    real = Path(__file__).parent / "data" / "vehicle_logs" / "arducopter_dronekit_flight_part.tlog"
    r = _run("analyze", str(bridge), "--vehicle-log", str(real), "--no-plots",
             "--out", str(tmp_path / "real"), cwd=tmp_path)
    assert r.returncode == 1
    assert r.stderr.startswith("error: ") and r.stderr.count("\n") == 1
    assert "no body-rate setpoints the autopilot used (ATTITUDE_TARGET)" in r.stderr
