"""Ctrl-C while flying a PX4 endpoint (not the bundled vehicle).

The documented behaviour: stop streaming and leave the vehicle to its offboard-loss failsafe
(no LAND command, no disarm), exit 130, the log finished. The vehicle is the scripted PX4 of
``test_bridge_handshake`` (real UDP on 127.0.0.1), identified as a real PX4.
"""

from __future__ import annotations

import json
import os
import signal
import threading
import time
from pathlib import Path

import pytest
from support.fake_vehicle import FakeVehicle, mavlink

from ucfas_mav.cli import main
from ucfas_mav.log.reader import open_log

CONFIG = (
    "mass_kg = 0.625\ngravity_mps2 = 9.8\ninertia_kgm2 = [0.0019005, 0.0019536, 0.0036894]\n"
    "thrust_min_n = 0.0\nthrust_max_n = 12.25\ntorque_max_nm = [0.5, 0.5, 0.5]\n"
)


def test_ctrl_c_on_px4_stops_streaming_and_leaves_the_failsafe(
    capsys: pytest.CaptureFixture[str], udp_port: int, tmp_path: Path
) -> None:
    cfg = tmp_path / "vehicle.toml"
    cfg.write_text(CONFIG)
    fake = FakeVehicle(udp_port, bundled=False, offboard_needs_stream_s=0.2)
    running = threading.Event()
    running.set()
    sent: dict[str, int] = {}

    def interrupt_when_flying() -> None:
        deadline = time.monotonic() + 30.0
        while running.is_set() and time.monotonic() < deadline:
            if fake.armed and fake.steps > 600:  # well into the flight
                sent["setpoints"] = len(fake.setpoints)
                os.kill(os.getpid(), signal.SIGINT)
                return
            time.sleep(0.01)

    thread = threading.Thread(target=interrupt_when_flying, daemon=True)
    thread.start()
    try:
        link = ("--connect", f"udpin:127.0.0.1:{udp_port}", "--heartbeat-timeout", "3", "--autopilot", "px4")
        plan = ("--config", str(cfg), "--trajectory", "hover", "--duration", "30")
        code = main(["fly", *link, *plan, "--json", "--logs", str(tmp_path / "logs")])
        stopped_at = len(fake.setpoints)
        time.sleep(0.3)
        after = len(fake.setpoints)
    finally:
        running.clear()
        thread.join(5.0)
        fake.close()
    out, err = capsys.readouterr()
    assert "setpoints" in sent, "the flight never got going"
    assert code == 130, (err, out)
    res = json.loads(out)
    assert res["exit_code"] == 130 and "offboard-loss failsafe" in res["message"]
    assert "COM_OF_LOSS_T" in res["message"] and "Traceback" not in err
    commands = [c for c, _ in fake.commands]
    assert mavlink.MAV_CMD_NAV_LAND not in commands
    assert (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) not in fake.commands  # left armed, to PX4
    assert fake.armed
    assert after == stopped_at  # nothing streamed after the bridge stopped
    assert stopped_at - sent["setpoints"] < 250  # stopped within about a second of vehicle time
    assert res["log_finished"] is True
    with open_log(res["log"]) as log:
        assert log.finished
        messages = [m.json()["message"] for m in log.iter_messages("/foxglove/log")]
    assert any("interrupted: stopped streaming setpoints" in m for m in messages)
