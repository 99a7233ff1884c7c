"""No re-entrancy: every control step of a flight runs from the bridge's one receive loop at one
stack depth, never inside a command to the autopilot, while the setpoint stream goes on through
the OFFBOARD, ARM and DISARM requests (real bundled vehicle in lockstep, real UDP)."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

os.environ.setdefault("MAVLINK20", "1")

import ucfas_mav.mavlink.autopilot as autopilot_module
from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.types import FlightPhase, StepRecord
from ucfas_mav.flight import bridge as bridge_module
from ucfas_mav.flight.bridge import BridgeConfig, ReentrancyError
from ucfas_mav.flight.session import open_session
from ucfas_mav.mavlink.autopilot import CommandRequest
from ucfas_mav.reference.trajectories import make_trajectory

AUTOPILOT_FILE = Path(autopilot_module.__file__).resolve()
BRIDGE_FILE = Path(bridge_module.__file__).resolve()


def _chain() -> tuple[str, ...]:
    """The functions from the recording callback up to ``Bridge.run`` (innermost first)."""
    names: list[str] = []
    f = sys._getframe(1)
    while f is not None:
        code = f.f_code
        path = Path(code.co_filename).resolve()
        assert path != AUTOPILOT_FILE, f"a control step inside the autopilot's {code.co_name}"
        names.append(code.co_name if path == BRIDGE_FILE else f"<{path.name}>")
        if path == BRIDGE_FILE and code.co_name == "run":
            return tuple(names)
        f = f.f_back
    raise AssertionError(f"a control step outside Bridge.run: {names}")


def test_every_control_step_runs_at_one_depth_and_none_inside_a_command() -> None:
    chains: dict[tuple[str, ...], int] = {}
    during_commands: dict[str, int] = {}
    phases: set[FlightPhase] = set()
    holder: dict[str, object] = {}

    def record(rec: StepRecord) -> None:
        chain = _chain()
        chains[chain] = chains.get(chain, 0) + 1
        phases.add(rec.phase)
        pending = holder["bridge"]._pending  # type: ignore[attr-defined]
        if isinstance(pending, CommandRequest):
            during_commands[pending.what] = during_commands.get(pending.what, 0) + 1

    with open_session() as fs:
        fs.identify(15.0)
        s = fs.configure(rate_hz=250.0)
        bridge = fs.bridge(UCFASController(s.params), make_trajectory("hover", duration_s=1.0),
                           BridgeConfig(rate_hz=250.0), record_step=record)
        holder["bridge"] = bridge
        flight = bridge.run()
    assert flight.exit_code == 0, flight.message
    assert {FlightPhase.PREFLIGHT, FlightPhase.TRACK, FlightPhase.LAND} <= phases
    # The stream goes on while the vehicle answers each command (PX4 needs it; lockstep time
    # advances only with setpoints), the steps answered from the bridge's loop.
    assert during_commands.get("switch to OFFBOARD", 0) >= 1
    assert during_commands.get("arm", 0) >= 1
    assert during_commands.get("disarm", 0) >= 1
    # One depth: record <- _step <- service <- _receive <- _loop <- (phase) <- _run <- run.
    assert {len(c) for c in chains} == {8}, list(chains)
    assert {c[1:5] for c in chains} == {("_step", "service", "_receive", "_loop")}
    assert {c[5] for c in chains} <= {"_preflight", "_fly", "_finish"}


def test_the_control_loop_refuses_to_run_inside_a_blocking_wait() -> None:
    """The guard: a control step entered from inside a blocking autopilot wait raises."""
    with open_session() as fs:
        fs.identify(15.0)
        s = fs.configure(rate_hz=250.0)
        bridge = fs.bridge(UCFASController(s.params), make_trajectory("hover", duration_s=1.0))
        ap = fs.autopilot
        ap.on_heartbeat = lambda st: bridge.service([])  # a nested loop, as the old callbacks made
        with pytest.raises(ReentrancyError):
            ap.complete(ap.request_armed_state(False, timeout_s=5.0))
        assert ap.waiting == 0
