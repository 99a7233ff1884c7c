"""Round trip: a closed-loop UC-FAS flight recorded to MCAP and read back.

Every raw frame byte-exact with its direction and host time, every decoded message equal
to pymavlink's decoding and valid against its generated jsonschema, every StepRecord
equal, metadata and attachment intact, the Foxglove topics in ENU/FLU, ``validate``
clean and ``replay --verify`` bit-identical.

``make_flight_log`` is shared with the log-tool and replay tests.
"""

from __future__ import annotations

import io
import json
import math
import os
import subprocess
import sys
import time as time_module
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from support.flight_log import (
    CONFIG_TOML,
    PERIOD_S,
    REPO,
    T0_NS,
    FlightLog,
    _v1_frame,
    make_flight_log,
)

from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core import frames
from ucfas_mav.core.types import (
    Command,
    ControlOutput,
    FlightPhase,
    Limit,
    ReferenceSample,
    StepRecord,
    VehicleState,
)
from ucfas_mav.log import schemas
from ucfas_mav.log.format import Direction, RunMetadata, step_from_dict, step_to_dict
from ucfas_mav.log.reader import open_log
from ucfas_mav.log.recorder import Recorder, RecorderError
from ucfas_mav.log.replay import verify_log
from ucfas_mav.log.tools import validate_log
from ucfas_mav.reference.trajectories import PaperSpiral

mavlink = mavutil.mavlink
@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> FlightLog:
    return make_flight_log(tmp_path_factory.mktemp("rt") / "flight.mcap")


def test_raw_frames_byte_exact(flight: FlightLog) -> None:
    with open_log(flight.path) as log:
        assert log.finished and log.damage == ""
        got = [(f.direction, f.raw, f.host_time_ns) for f in log.iter_frames()]
    assert got == flight.frames
    assert any(raw[0] == 0xFE for _d, raw, _t in got)  # the MAVLink 1 frame
    assert any(raw[0] == 0xFD and raw[2] & 1 for _d, raw, _t in got)  # signed frames


def test_decoded_messages_equal_pymavlink_and_valid_json_schema(flight: FlightLog) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    parser = mavlink.MAVLink(None)
    expected: dict[tuple[str, str], list[dict]] = {}
    for direction, raw, _t in flight.frames:
        msg = parser.decode(bytearray(raw))
        key = (direction.value, msg.get_type())
        expected.setdefault(key, []).append(schemas.normalize_fields(schemas.fields_of_message(msg)))
    got: dict[tuple[str, str], list[dict]] = {}
    with open_log(flight.path) as log:
        validators = {
            ch.topic: jsonschema.Draft202012Validator(json.loads(ch.schema_data)) for ch in log.channels
        }
        for m in log.iter_decoded():
            validators[f"/mavlink/{m.direction.value}/{m.name}"].validate(m.fields)
            got.setdefault((m.direction.value, m.name), []).append(m.fields)
        for message in log.iter_messages():  # every message on every channel fits its schema
            validators[message.topic].validate(message.json())
    assert got == expected
    # the conventions: strings, uint8 arrays as integers, non-finite floats as strings
    (text,) = got[("rx", "STATUSTEXT")]
    assert text["text"] == "offboard: ready \ufffd\ufffd\ufffd"  # pymavlink: ASCII with replacement
    (ftp,) = got[("rx", "FILE_TRANSFER_PROTOCOL")]
    assert ftp["payload"] == list(range(251))
    (cmd,) = got[("tx", "COMMAND_LONG")]
    assert (cmd["param3"], cmd["param5"], cmd["param6"]) == ("NaN", "Infinity", "-Infinity")
    (param,) = got[("rx", "PARAM_VALUE")]
    assert param["param_id"] == "UCF_THR_MAX" and param["param_value"] == 30.0


def test_steps_equal(flight: FlightLog) -> None:
    with open_log(flight.path) as log:
        steps = list(log.iter_steps())
        arrays = log.steps_arrays()
    assert steps == flight.steps
    assert type(steps[20].output.diagnostics).__name__ == "UCFASDiagnostics"
    assert len(arrays) == len(flight.steps)
    k = 123
    rec = flight.steps[k]
    assert tuple(arrays.position_ned_m[k]) == rec.state.position_ned_m
    assert tuple(arrays.reference_snap_ned_mps4[k]) == rec.reference.snap_ned_mps4
    assert arrays.thrust_n[k] == rec.output.command.thrust_n
    assert arrays.phase[k] == rec.phase.value and arrays.step[k] == k
    assert arrays.latency_s[k] == rec.latency_s
    assert arrays.diagnostics["u0"][k] == rec.output.diagnostics.u0
    assert tuple(arrays.diagnostics["u2"][k]) == rec.output.diagnostics.u2
    assert math.isnan(arrays.diagnostics["u0"][0])  # preflight: no diagnostics
    expected_err = [a - b for a, b in zip(rec.state.position_ned_m, rec.reference.position_ned_m)]
    assert list(arrays.error_position_ned_m[k]) == expected_err


def test_step_dict_round_trip_non_finite() -> None:
    nan = math.nan
    state = VehicleState(1.0, (nan, 0.0, -1.0), (math.inf, 0.0, 0.0), (0.0, 0.1, 3.0), (0.0, 0.0, 0.0))
    ref = PaperSpiral().sample(1.0)
    rec = StepRecord(
        4,
        FlightPhase.TRACK,
        state,
        ref,
        ControlOutput(Command(1.0, (0.0, -0.0, 0.1)), Limit.GUARD_NONFINITE),
        10,
        25,
        1e-6,
        2e-6,
    )
    d = json.loads(schemas.dumps(step_to_dict(rec)))
    assert d["state"]["position_ned_m"][0] == "NaN" and d["state"]["velocity_ned_mps"][0] == "Infinity"
    assert d["limit_names"] == ["GUARD_NONFINITE"]
    back = step_from_dict(d)
    assert math.isnan(back.state.position_ned_m[0]) and back.state.velocity_ned_mps[0] == math.inf
    assert back.reference == rec.reference and back.output == rec.output
    assert math.copysign(1.0, back.output.command.torque_frd_nm[1]) == -1.0
    assert d["timing"]["latency_s"] == rec.latency_s == (25 - 10) * 1e-9


@pytest.mark.parametrize("writer", ["process", "thread"])
def test_non_finite_and_overflowing_steps_are_written_as_strings(tmp_path: Path, writer: str) -> None:
    """The process writer skips the NaN check when the numbers it unpacked are finite; a
    step whose numbers are finite but whose error overflows (1e308 - -1e308), or whose
    diagnostics hold an infinity, must still be written with "Infinity", never null."""
    from dataclasses import dataclass as _dataclass

    @_dataclass(frozen=True)
    class Diag:
        gain: float
        pair: tuple[float, float]
        count: int

    big = 1.7e308
    ref = PaperSpiral().sample(1.0)
    cases = [
        (
            VehicleState(1.0, (big, 0.0, -1.0), (0.0,) * 3, (0.0, 0.0, 3.0), (0.0,) * 3),
            ReferenceSample(1.0, (-big, 0.0, -1.0)),
            None,
        ),
        (
            VehicleState(1.0, (0.0, 0.0, -1.0), (0.0,) * 3, (0.0, 0.0, 0.0), (0.0,) * 3),
            ref,
            Diag(math.inf, (1.0, -math.inf), 3),
        ),
        (
            VehicleState(1.0, (math.nan, 0.0, -1.0), (0.0,) * 3, (0.0, 0.0, 0.0), (0.0,) * 3),
            ref,
            Diag(0.5, (1.0, 2.0), 4),
        ),
        (
            VehicleState(1.0, (0.0, 0.0, -1.0), (0.0,) * 3, (0.0, 0.0, 0.0), (0.0,) * 3),
            ref,
            Diag(0.5, (1.0, 2.0), 5),
        ),
    ]
    path = tmp_path / f"{writer}.mcap"
    rec = Recorder(path, RunMetadata(), writer=writer)
    for k, (state, reference, diag) in enumerate(cases):
        out = ControlOutput(Command(1.0, (0.0, 0.0, 0.0)), Limit.NONE, diag)
        rec.step(StepRecord(k, FlightPhase.TRACK, state, reference, out, T0_NS + k, T0_NS + k + 5, 0.0, 0.0))
    assert rec.close().finished
    with open_log(path) as log:
        raw = [m.data for m in log.iter_messages("/ucfas/step")]
    assert len(raw) == len(cases)
    # the only nulls: "diagnostics" and "diagnostics_type" of a step without diagnostics
    assert [d.count(b"null") for d in raw] == [2 if c[2] is None else 0 for c in cases]
    steps = [json.loads(d) for d in raw]
    assert steps[0]["error"]["position_ned_m"][0] == "Infinity"
    assert steps[1]["diagnostics"] == {"gain": "Infinity", "pair": [1.0, "-Infinity"], "count": 3}
    assert steps[2]["state"]["position_ned_m"][0] == "NaN" and steps[2]["error"]["position_ned_m"][0] == "NaN"
    assert steps[3]["diagnostics"] == {"gain": 0.5, "pair": [1.0, 2.0], "count": 5}
    for d, (state, reference, _diag) in zip(steps, cases):
        back = step_from_dict(d)
        assert back.reference.position_ned_m == reference.position_ned_m
        assert [math.isnan(v) for v in back.state.position_ned_m] == [
            math.isnan(v) for v in state.position_ned_m
        ]


def test_metadata_and_attachment(flight: FlightLog) -> None:
    with open_log(flight.path) as log:
        run = log.run
        assert log.attachments == [("config.toml", "application/toml", CONFIG_TOML.encode())]
        summary = log.metadata["summary"]
    assert run == flight.metadata
    assert set(run.versions) >= {"python", "pymavlink", "numpy", "mcap", "orjson", "ucfas-mav"}
    assert UCFASController.from_config(run.controller_config).to_config() == flight.controller.to_config()
    assert int(summary["dropped"]) == 0 and int(summary["total_messages"]) > 0


def _rotate(q: tuple[float, float, float, float], v: tuple[float, float, float]) -> list[float]:
    w, x, y, z = q
    m = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return [sum(m[i][j] * v[j] for j in range(3)) for i in range(3)]


def test_foxglove_topics_enu_flu(flight: FlightLog) -> None:
    with open_log(flight.path) as log:
        schema_names = {ch.topic: ch.schema_name for ch in log.channels}
        tfs = [m for m in log.iter_messages("/foxglove/tf")]
        paths = [m.json() for m in log.iter_messages("/foxglove/path_flown")]
        setpoints = [m.json() for m in log.iter_messages("/foxglove/setpoint")]
        logs = [m.json() for m in log.iter_messages("/foxglove/log")]
    assert schema_names["/foxglove/tf"] == "foxglove.FrameTransform"
    assert schema_names["/foxglove/path_flown"] == "foxglove.PosesInFrame"
    assert schema_names["/foxglove/path_reference"] == "foxglove.PosesInFrame"
    assert schema_names["/foxglove/setpoint"] == "foxglove.PoseInFrame"
    assert schema_names["/foxglove/log"] == "foxglove.Log"
    # 50 Hz of a 250 Hz loop: every 5th step
    assert len(tfs) == len(flight.steps) // 5
    by_time = {r.setpoint_sent_ns: r for r in flight.steps}
    for m in tfs[::7]:
        tf = m.json()
        rec = by_time[m.publish_time_ns]  # host time (a lockstep log's log time is the vehicle's)
        assert tf["parent_frame_id"] == "enu" and tf["child_frame_id"] == "base_link"
        n, e, d = rec.state.position_ned_m
        assert (tf["translation"]["x"], tf["translation"]["y"], tf["translation"]["z"]) == (e, n, -d)
        r = tf["rotation"]
        q_enu = (r["w"], r["x"], r["y"], r["z"])
        q_ned = frames.euler_zyx_to_quat(*rec.state.euler_rad)
        for v_frd in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)):
            v_ned = _rotate(q_ned, v_frd)
            want_enu = (v_ned[1], v_ned[0], -v_ned[2])
            got_enu = _rotate(q_enu, (v_frd[0], -v_frd[1], -v_frd[2]))  # same axis in FLU
            assert got_enu == pytest.approx(want_enu, abs=1e-12)
        assert tf["timestamp"] == {"sec": m.log_time_ns // 10**9, "nsec": m.log_time_ns % 10**9}
    assert paths and len(paths[-1]["poses"]) == math.ceil(len(flight.steps) * PERIOD_S * 10)
    assert setpoints[0]["frame_id"] == "enu"
    assert [entry["message"] for entry in logs] == [f"step {k}" for k in range(50, len(flight.steps), 100)]
    assert all(entry["level"] == 2 for entry in logs)


def test_validate_and_replay_verify(flight: FlightLog) -> None:
    report = validate_log(flight.path)
    assert report.ok, report.describe()
    assert report.checked["frames"] == len(flight.frames)
    assert report.checked["decoded"] == len(flight.frames)
    with open_log(flight.path) as log:
        result = verify_log(log)
    assert result.ok, result.describe()
    assert result.compared == 400 and result.skipped == 15
    assert result.inferred_resets == ()
    proc = subprocess.run(
        [sys.executable, "-m", "ucfas_mav", "replay", str(flight.path), "--verify"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert proc.returncode == 0, proc.stderr
    assert "400 steps, bit-identical" in proc.stdout


def test_replay_detects_a_one_ulp_change(tmp_path: Path) -> None:
    flight = make_flight_log(tmp_path / "tampered.mcap", track_steps=60, rejoin_steps=20, tamper_step=47)
    proc = subprocess.run(
        [sys.executable, "-m", "ucfas_mav", "replay", str(flight.path), "--verify"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=REPO,
    )
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "step 47 (track): thrust_n" in proc.stdout
    assert "DIVERGED after 37 identical steps" in proc.stdout
    assert "Traceback" not in proc.stderr


def test_recorder_refuses_existing_file_and_counts_drops(tmp_path: Path) -> None:
    from ucfas_mav.log.recorder import RecorderError

    path = tmp_path / "x.mcap"
    path.write_bytes(b"old flight")
    with pytest.raises(RecorderError, match="already exists"):
        Recorder(path, RunMetadata())
    assert path.read_bytes() == b"old flight"
    rec = Recorder(tmp_path / "y.mcap", RunMetadata(), max_queue=0)
    rec.frame(Direction.RX, _v1_frame(0), T0_NS)
    rec.log("info", "dropped too")
    summary = rec.close()
    assert summary.dropped == 2 and summary.finished
    with open_log(tmp_path / "y.mcap") as log:
        assert log.metadata["summary"]["dropped"] == "2"
        (warning,) = [m.json() for m in log.iter_messages("/foxglove/log")]
    assert warning["level"] == 3 and "dropped 2" in warning["message"]
    after = Recorder(tmp_path / "z.mcap", RunMetadata())
    after.close()
    after.frame(Direction.RX, _v1_frame(0), T0_NS)  # after close: counted, not raised
    assert after.dropped == 1


def test_process_and_thread_writers_write_the_same_messages(flight: FlightLog, tmp_path: Path) -> None:
    threaded = make_flight_log(tmp_path / "thread.mcap", writer="thread")

    def messages(path: Path) -> list[tuple[str, int, int, bytes]]:
        with open_log(path) as log:
            return [(m.topic, m.log_time_ns, m.publish_time_ns, m.data) for m in log.iter_messages()]

    a, b = messages(flight.path), messages(threaded.path)
    assert len(a) == len(b) > 3000
    assert sorted(a) == sorted(b)  # same messages, byte for byte (chunking may differ)


def test_close_wakes_a_napping_writer_and_everything_is_written(tmp_path: Path) -> None:
    """The writer process naps between batches (the data waits in the pipe); close() wakes
    it, so closing takes no nap, and every item queued before close() is in the file."""
    import time

    path = tmp_path / "nap.mcap"
    rec = Recorder(path, RunMetadata(), writer="process", writer_batch_s=30.0, flush_interval_s=30.0)
    for k in range(2000):
        rec.frame(Direction.RX, _v1_frame(k % 256), T0_NS + k)
    time.sleep(1.5)  # the writer has drained the pipe (idle naps last <= 1 s) and naps 30 s now
    rec.frame(Direction.TX, _v1_frame(7), T0_NS + 5000)
    t0 = time.monotonic()
    summary = rec.close()
    assert time.monotonic() - t0 < 5.0  # not the 30 s nap
    assert summary.finished and summary.dropped == 0
    with open_log(path) as log:
        frames = list(log.iter_frames())
    assert len(frames) == 2001 and frames[-1].raw == _v1_frame(7)


@pytest.mark.parametrize("name", ["flush_interval_s", "feed_interval_s", "writer_batch_s"])
@pytest.mark.parametrize("value", [-0.1, math.nan, 61.0, "1"])
def test_recorder_intervals_are_checked(tmp_path: Path, name: str, value: object) -> None:
    with pytest.raises(RecorderError, match=name):
        Recorder(tmp_path / "bad.mcap", RunMetadata(), **{name: value})
    assert not (tmp_path / "bad.mcap").exists()


def test_no_fork_falls_back_to_the_thread_writer(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def no_fork() -> int:
        raise OSError("fork not allowed here")

    monkeypatch.setattr(os, "fork", no_fork)
    rec = Recorder(tmp_path / "t.mcap", RunMetadata(), writer="process")
    assert rec.writer_kind == "thread"
    rec.frame(Direction.RX, _v1_frame(1), T0_NS)
    assert rec.close().finished
    with open_log(tmp_path / "t.mcap") as log:
        assert [f.raw for f in log.iter_frames()] == [_v1_frame(1)]


@pytest.mark.parametrize("writer", ["process", "thread"])
def test_malformed_items_are_dropped_not_fatal(tmp_path: Path, writer: str) -> None:
    path = tmp_path / f"{writer}.mcap"
    rec = Recorder(path, RunMetadata(), writer=writer)
    rec.frame("sideways", _v1_frame(0), T0_NS)  # not a direction
    rec.frame(Direction.RX, _v1_frame(1), 1.5e18)  # a float time
    rec.frame("tx", _v1_frame(2), T0_NS + 2)  # a direction by value is fine
    rec.log(99, "level out of range", T0_NS + 3)
    rec.frame(Direction.RX, _v1_frame(3), T0_NS + 4)
    summary = rec.close()
    assert summary.finished
    with open_log(path) as log:
        frames = [(f.direction, f.raw) for f in log.iter_frames()]
    assert (Direction.TX, _v1_frame(2)) in frames and (Direction.RX, _v1_frame(3)) in frames
    assert summary.malformed_items >= 1 and summary.dropped >= 1
    assert "sideways" in summary.malformed_first or "float" in summary.malformed_first
    assert validate_log(path).ok


def test_fast_message_path_writes_the_same_bytes_as_mcap() -> None:
    import io
    import random

    from mcap.writer import Writer

    from ucfas_mav.log._mcap_sink import MessageSink

    rng = random.Random(5)
    items = [
        (
            rng.choice((1, 2, 3)),
            T0_NS + rng.randrange(-(10**6), 10**9),
            bytes(rng.randrange(256) for _ in range(rng.randrange(80))),
        )
        for _ in range(3000)
    ]
    outputs = []
    for fast in (True, False):
        stream = io.BytesIO()
        w = Writer(stream, chunk_size=4096)
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        w.register_channel("/a", "json", sid)
        w.register_channel("/b", "json", sid)
        sink = MessageSink(w)
        assert sink.fast
        for i, (cid, t, data) in enumerate(items):
            if cid == 3 and i < 1500:  # channel 3 appears mid-chunk, registered on the way
                continue
            if i == 1500:
                sink.sync()
                w.register_channel("/c", "json", sid)
            if fast:
                sink.add(cid, t, data, t + i)
            else:
                w.add_message(cid, t, data, t + i)
            if i % 700 == 0:
                sink.sync()
                w.flush()
        sink.sync()
        w.finish()
        outputs.append(stream.getvalue())
    assert outputs[0] == outputs[1]
    assert len(outputs[0]) > 100_000


def test_message_sink_falls_back_to_the_public_api_on_an_unchecked_mcap(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    import io

    from mcap.reader import make_reader
    from mcap.writer import Writer

    from ucfas_mav.log import _mcap_sink

    monkeypatch.setattr(_mcap_sink.metadata, "version", lambda name: "9.0.0")
    _mcap_sink.fast_path_supported.cache_clear()
    try:
        assert not _mcap_sink.fast_path_supported()
        stream = io.BytesIO()
        w = Writer(stream)
        w.start()
        sid = w.register_schema("s", "jsonschema", b"{}")
        cid = w.register_channel("/a", "json", sid)
        sink = _mcap_sink.MessageSink(w)
        sink.channel(cid)
        assert not sink.fast
        for i in range(10):
            sink.put(cid, T0_NS + i, b"{}")
        sink.sync()
        w.finish()
        stream.seek(0)
        times = [m.log_time for _, _, m in make_reader(stream).iter_messages()]
        assert times == [T0_NS + i for i in range(10)]
    finally:
        monkeypatch.undo()
        _mcap_sink.fast_path_supported.cache_clear()
    assert _mcap_sink.fast_path_supported()  # the installed mcap is a checked one


def test_new_log_recorder_skips_a_name_taken_in_the_race(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Another process creates the file between the name check and the exclusive create."""
    from ucfas_mav.log import recorder as recorder_module
    real = recorder_module.default_log_path
    taken: list[Path] = []

    def racing(logs_dir: str | Path, vehicle: str) -> Path:
        # one stamp for both attempts: a second boundary between them must not rename the file
        path = real(logs_dir, vehicle, stamp="20261217-120000")
        if not taken:
            path.write_bytes(b"the other process's log")
            taken.append(path)
        return path

    monkeypatch.setattr(recorder_module, "default_log_path", racing)
    rec = recorder_module.new_log_recorder(tmp_path, "sim", RunMetadata(vehicle="sim"))
    assert rec.close().finished
    assert rec.path != taken[0] and rec.path.name.endswith("_sim-2.mcap")
    assert taken[0].read_bytes() == b"the other process's log"


def test_processes_started_together_get_a_log_each(tmp_path: Path) -> None:
    code = (
        "import sys, time\n"
        "from ucfas_mav.log.recorder import RunMetadata, new_log_recorder\n"
        "time.sleep(max(0.0, float(sys.argv[2]) - time.time()))\n"
        "rec = new_log_recorder(sys.argv[1], 'sim', RunMetadata())\n"
        "rec.close()\n"
        "print(rec.path)\n"
    )
    start = f"{time_module.time() + 1.5:.3f}"  # the same instant for all (one second, mostly)
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code, str(tmp_path), start],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            cwd=REPO,
        )
        for _ in range(4)
    ]
    outs = [p.communicate(timeout=60) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1] for o in outs]
    paths = {Path(o[0].strip()) for o in outs}
    assert len(paths) == 4 and all(validate_log(p).ok for p in paths)


def _sink_file(monkeypatch: pytest.MonkeyPatch, *, batch: bool, fast: bool) -> bytes:
    """2,000 messages of 1-300 bytes on three channels through the sink, 4 KiB chunks."""
    import io

    from mcap.writer import Writer

    from ucfas_mav.log import _mcap_sink

    rng = np.random.default_rng(7)
    n = 2000
    channel_of = rng.integers(0, 3, n)
    datas = [bytes(rng.integers(0, 256, int(k), dtype=np.uint8)) for k in rng.integers(1, 300, n)]
    log_times = T0_NS + np.cumsum(rng.integers(0, 1000, n))
    publish_times = log_times + rng.integers(0, 50, n)
    with monkeypatch.context() as m:
        if not fast:
            m.setattr(_mcap_sink.metadata, "version", lambda name: "9.0.0")
        _mcap_sink.fast_path_supported.cache_clear()
        try:
            stream = io.BytesIO()
            w = Writer(stream, chunk_size=4096)
            w.start()
            sid = w.register_schema("s", "jsonschema", b"{}")
            cids = [w.register_channel(f"/c{k}", "json", sid) for k in range(3)]
            sink = _mcap_sink.MessageSink(w)
            for cid in cids:
                sink.channel(cid)
            assert sink.fast == fast
            channel_ids = np.array(cids)[channel_of]
            if batch:
                sink.add_batch(channel_ids, log_times, datas, publish_times)
            else:
                for message in zip(channel_ids.tolist(), log_times.tolist(), datas, publish_times.tolist()):
                    sink.add(*message)
            sink.sync()
            w.finish()
        finally:
            _mcap_sink.fast_path_supported.cache_clear()
    return stream.getvalue()


def test_message_sink_batch_writes_the_file_its_loop_and_the_public_api_write(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from mcap.reader import make_reader

    loop = _sink_file(monkeypatch, batch=False, fast=True)
    assert _sink_file(monkeypatch, batch=True, fast=True) == loop
    assert _sink_file(monkeypatch, batch=True, fast=False) == loop
    reader = make_reader(io.BytesIO(loop))
    assert sum(1 for _ in reader.iter_messages()) == 2000
    assert len(list(reader.get_summary().chunk_indexes)) > 20  # the batch crossed many chunk ends
