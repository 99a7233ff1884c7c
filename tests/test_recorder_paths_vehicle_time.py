"""The Foxglove paths are sampled on vehicle time: a lockstep flight (vehicle time running
ten times faster than the host's) still gets a pose every 0.1 s of flight, so the spiral
drawn in Foxglove is smooth."""

from __future__ import annotations

from pathlib import Path

from ucfas_mav.core.types import (
    Command,
    ControlOutput,
    FlightPhase,
    ReferenceSample,
    StepRecord,
    VehicleState,
)
from ucfas_mav.log.format import RunMetadata
from ucfas_mav.log.reader import open_log
from ucfas_mav.log.recorder import Recorder

T0_NS = 1_700_000_000_000_000_000


def test_paths_sampled_on_vehicle_time(tmp_path: Path) -> None:
    path = tmp_path / "lockstep.mcap"
    rec = Recorder(path, RunMetadata(vehicle="sim", rate_hz=250.0), path_sample_hz=10.0,
                   path_publish_interval_s=0.5, writer="thread")
    out = ControlOutput(Command(6.0, (0.0, 0.0, 0.0)))
    steps = 2500  # 10 s of vehicle time at 250 Hz, in 1 s of host time
    for k in range(steps):
        t_s = k * 0.004
        state = VehicleState(t_s, (float(k), 0.0, -1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        ref = ReferenceSample(t_s, (float(k), 0.0, -1.0))
        rx_ns = T0_NS + k * 400_000
        rec.step(StepRecord(k, FlightPhase.TRACK, state, ref, out, rx_ns, rx_ns + 100_000, 1e-5, 1e-4))
    assert rec.close().finished
    with open_log(path) as log:
        flown = [m.json() for m in log.iter_messages("/foxglove/path_flown")]
        reference = [m.json() for m in log.iter_messages("/foxglove/path_reference")]
    assert flown and reference
    poses = flown[-1]["poses"]
    # one pose per 0.1 s of vehicle time (25 steps): 100, not the 10 a host-time clock would take
    assert len(poses) >= 99 and len(reference[-1]["poses"]) == len(poses)
    east = [p["position"]["x"] for p in poses]  # ENU x = NED east... north is ENU y
    north = [p["position"]["y"] for p in poses]
    assert east == [0.0] * len(poses)
    assert north[:3] == [0.0, 25.0, 50.0]
