"""The regex fast paths for the recorder's own JSON layout give exactly what the JSON decoder
gives, and any other layout (key order, spacing) falls back to the decoder with the same result."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from support.synthetic_log import SynthSpec, write_synthetic_log

from ucfas_mav.analysis import run as analysis
from ucfas_mav.analysis.run import analyze

SERIES = ("step", "time_s", "host_s", "position_ned_m", "reference_ned_m", "euler_rad", "reference_yaw_rad",
          "thrust_n", "torque_frd_nm", "limits", "latency_ms", "setpoint_sent_ns")


def _same(a: analysis.RunAnalysis, b: analysis.RunAnalysis) -> None:
    da, db = a.to_dict(), b.to_dict()
    for d in (da, db):
        d.pop("analysis_s")
        d.pop("log")
    assert da == db
    for name in SERIES:
        x, y = getattr(a.series, name), getattr(b.series, name)
        assert x.dtype == y.dtype and np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), name
    assert a.series.phase.tolist() == b.series.phase.tolist()


def _rewrite(src: Path, dst: Path, edit: Callable[[str, int, bytes], bytes]) -> None:
    """Copy a log message by message, each message's bytes through ``edit(topic, sequence, data)``."""
    with open(src, "rb") as f_in, open(dst, "wb") as f_out:
        reader = make_reader(f_in)
        writer = Writer(f_out, compression=CompressionType.ZSTD)
        writer.start("rewritten", "test")
        channels: dict[str, int] = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.topic not in channels:
                sid = writer.register_schema(schema.name, schema.encoding, schema.data) if schema else 0
                enc = channel.message_encoding
                channels[channel.topic] = writer.register_channel(channel.topic, enc, sid)
            data = edit(channel.topic, message.sequence, message.data)
            writer.add_message(channels[channel.topic], message.log_time, data, message.publish_time,
                               message.sequence)
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, record.metadata)
        writer.finish()


@pytest.fixture(scope="module")
def log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("fast") / "run.mcap"
    write_synthetic_log(path, SynthSpec(preflight_s=0.4, takeoff_s=0.4, track_s=3.2, hold_s=0.4, land_s=0.8,
                                        settle_s=1.0, nan_steps=(250, 600), missed=(333,), near_miss=(),
                                        seq_skips={7: 4}, other_seq_skips={}))
    return path


def test_fast_paths_equal_json_decoding(log: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    fast = analyze(log, settle_s=1.0)
    monkeypatch.setattr(analysis, "FAST_PATHS", False)
    slow = analyze(log, settle_s=1.0)
    _same(fast, slow)
    assert fast.nonfinite_steps == 2 and fast.messages_lost == 4
    assert fast.tracking is not None and fast.tracking.position_rms_m == pytest.approx(0.1, abs=1e-12)


def test_foreign_layout_falls_back_to_json(
    log: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The same messages re-written with sorted keys and spaces (another writer's JSON)."""
    other = tmp_path / "other.mcap"
    _rewrite(log, other, lambda _t, _s, data: json.dumps(json.loads(data), sort_keys=True).encode())
    taken: list[bool] = []
    for name in ("_steps_fast", "_raw_fast"):
        original = getattr(analysis._Collector, name)

        def spy(self: analysis._Collector, datas: list[bytes], _f=original) -> bool:
            taken.append(_f(self, datas))
            return taken[-1]

        monkeypatch.setattr(analysis._Collector, name, spy)
    ours = analyze(log, settle_s=1.0)
    assert taken and all(taken)  # the recorder's layout: every batch on the fast paths
    taken.clear()
    theirs = analyze(other, settle_s=1.0)
    assert taken and not any(taken)  # the foreign layout: every batch decoded as JSON
    _same(ours, theirs)


@pytest.mark.parametrize("bad", [b"null", b"true", b"{}", b'"x"', b"1e400", b"01"])
def test_non_numbers_in_the_recorders_layout_leave_the_fast_path(
    log: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, bad: bytes
) -> None:
    """A value the regexes capture but that is no JSON number (``null`` read as NaN, ``true``
    as 1.0, ...) must send its batch to the JSON decoder, never into the columns."""
    edited = tmp_path / "edited.mcap"

    def edit(topic: str, sequence: int, data: bytes) -> bytes:
        if topic == analysis.STEP_TOPIC and json.loads(data)["step"] == 400:
            head, _, tail = data.partition(b'"thrust_n":')
            return head + b'"thrust_n":' + bad + tail[tail.index(b","):]
        if topic == analysis.RAW_TOPIC and sequence == 50 and bad == b"01":
            head, _, tail = data.partition(b'"seq":')
            return head + b'"seq":' + bad + tail[tail.index(b","):]
        return data

    _rewrite(log, edited, edit)
    fast = analyze(edited, settle_s=1.0)
    monkeypatch.setattr(analysis, "FAST_PATHS", False)
    slow = analyze(edited, settle_s=1.0)
    _same(fast, slow)
    assert fast.decode_errors == slow.decode_errors
