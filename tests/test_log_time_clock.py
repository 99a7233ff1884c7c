"""Log time in lockstep: on the vehicle's clock (anchored to the host's at the first state),
publish time on the host's, so Foxglove and PlotJuggler play a lockstep flight at flight
speed; real-time logs keep host log times; logs of the earlier format (host log times in
lockstep too) still read, validate, replay --verify and analyse."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader
from pymavlink.dialects.v20 import common as mavlink

from ucfas_mav.analysis.run import analyze
from ucfas_mav.core.types import (
    Command,
    ControlOutput,
    FlightPhase,
    ReferenceSample,
    StepRecord,
    VehicleState,
)
from ucfas_mav.log.format import Direction, RunMetadata
from ucfas_mav.log.reader import open_log
from ucfas_mav.log.recorder import Recorder
from ucfas_mav.log.replay import verify_log
from ucfas_mav.log.tools import validate_log

T0_NS = 1_700_000_000_000_000_000
OLD_LOG = Path(__file__).parent / "data" / "fly_lockstep_hover_host_log_time.mcap"


def _record(path: Path, *, lockstep: bool, steps: int = 300) -> None:
    """A loop whose vehicle clock runs ten times faster than the host's (lockstep-like): per
    period (4 ms of vehicle time, 0.4 ms of host time) an ATTITUDE in, a step, a setpoint out."""
    meta = RunMetadata(vehicle="sim", rate_hz=250.0, extra={"lockstep": str(lockstep)})
    rec = Recorder(path, meta, writer="thread")
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    bridge = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    out = ControlOutput(Command(6.0, (0.0, 0.0, 0.0)))
    rec.log("info", "handshake", T0_NS - 5_000_000)
    for k in range(steps):
        host = T0_NS + k * 400_000
        t_s = k * 0.004
        att = mavlink.MAVLink_attitude_message(4 * k, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0).pack(vehicle)
        rec.frame(Direction.RX, bytes(att), host + 10_000)
        state = VehicleState(t_s, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), (0.01, 0.0, 0.0), (0.0, 0.0, 0.0))
        sp = mavlink.MAVLink_set_actuator_control_target_message(4000 * k, 0, 1, 1, [0.0] * 8).pack(bridge)
        rec.frame(Direction.TX, bytes(sp), host + 100_000)
        rec.step(StepRecord(k, FlightPhase.TRACK, state, ReferenceSample(t_s, (0.0, 0.0, -1.0)), out,
                            host + 10_000, host + 100_000, 1e-5, 1e-4))
    assert rec.close().finished


def _times(path: Path) -> tuple[dict[str, str], dict[str, list[tuple[int, int]]]]:
    with open(path, "rb") as f:
        reader = make_reader(f)
        clock = next((m.metadata for m in reader.iter_metadata() if m.name == "clock"), {})
        out: dict[str, list[tuple[int, int]]] = {}
        for _s, ch, msg in reader.iter_messages(log_time_order=False):
            out.setdefault(ch.topic, []).append((msg.log_time, msg.publish_time))
    return clock, out


def test_lockstep_log_time_is_the_vehicle_clock(tmp_path: Path) -> None:
    path = tmp_path / "lockstep.mcap"
    _record(path, lockstep=True)
    clock, times = _times(path)
    assert clock == {"log_time": "vehicle", "publish_time": "host"}
    steps = times["/ucfas/step"]
    anchor = T0_NS + 10_000  # the first ATTITUDE's host time, at vehicle time 0
    assert [log for log, _ in steps] == [anchor + k * 4_000_000 for k in range(len(steps))]
    assert [pub for _, pub in steps] == [T0_NS + k * 400_000 + 100_000 for k in range(len(steps))]
    # a setpoint is logged just after the state it answers (host delay kept, under one period)
    sent = times["/mavlink/tx/SET_ACTUATOR_CONTROL_TARGET"]
    assert [log for log, _ in sent] == [anchor + k * 4_000_000 + 90_000 for k in range(len(sent))]
    # before the first state: host time, leading up to the anchor
    (log_line,) = times["/foxglove/log"]
    assert log_line == (T0_NS - 5_000_000, T0_NS - 5_000_000)
    for topic, rows in times.items():
        logs = [log for log, _ in rows]
        assert logs == sorted(logs), topic
    assert validate_log(path).ok
    a = analyze(path)
    assert a.log_time_clock == "vehicle"
    assert a.duration_s == pytest.approx((T0_NS + 299 * 400_000 + 100_000 - (T0_NS - 5_000_000)) * 1e-9)
    with open_log(path) as log:  # frames: host time from the publish time, log time beside it
        frames = list(log.iter_frames(Direction.TX))
    assert frames[1].host_time_ns - frames[0].host_time_ns == 400_000
    assert frames[1].log_time_ns - frames[0].log_time_ns == 4_000_000


def test_real_time_log_time_is_the_host_clock(tmp_path: Path) -> None:
    path = tmp_path / "realtime.mcap"
    _record(path, lockstep=False, steps=50)
    clock, times = _times(path)
    assert clock == {"log_time": "host", "publish_time": "host"}
    assert all(log == pub for rows in times.values() for log, pub in rows)
    assert analyze(path).log_time_clock == "host"


def test_log_of_the_earlier_format_still_reads_validates_replays_and_analyses() -> None:
    clock, times = _times(OLD_LOG)
    assert clock == {}  # written before the clock record existed: host log times
    with open_log(OLD_LOG) as log:
        assert log.finished
        frames = list(log.iter_frames())
        assert frames and all(f.log_time_ns == f.host_time_ns for f in frames[:200])
        result = verify_log(log)
    assert result.ok, result.describe()
    assert validate_log(OLD_LOG).ok
    a = analyze(OLD_LOG, settle_s=0.5)
    assert a.log_time_clock == "host" and a.tracking is not None and a.tracking.position_rms_m < 1e-3
    assert a.timing is not None and a.timing.setpoint_gaps == 0 and a.timing.period_clock == "vehicle"
    assert [m.mode for m in a.modes][:2] == ["AUTO.LOITER", "OFFBOARD"]
    assert a.duration_s == pytest.approx((max(pub for rows in times.values() for _, pub in rows)
                                          - min(log for rows in times.values() for log, _ in rows)) * 1e-9,
                                         abs=1e-3)
