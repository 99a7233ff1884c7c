"""Log tools on files a hostile or crashed run leaves: an inflated chunk claim, frames of ids
the dialect lacks, a recording that ends on a chunk boundary."""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path

from mcap.reader import make_reader
from support.synthetic_log import SynthSpec, write_synthetic_log

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink

from ucfas_mav.log.recorder import Direction, Recorder, RunMetadata
from ucfas_mav.log.tools import recover_log, validate_log


def test_validate_rejects_a_chunk_claiming_one_tebibyte(tmp_path: Path) -> None:
    p = tmp_path / "tib.mcap"
    write_synthetic_log(p, SynthSpec(track_s=2.0))
    assert validate_log(p).ok
    data = bytearray(p.read_bytes())
    with open(p, "rb") as f:
        offset = make_reader(f).get_summary().chunk_indexes[0].chunk_start_offset
    struct.pack_into("<Q", data, offset + 1 + 8 + 16, 1 << 40)  # opcode, length, start, end, size
    p.write_bytes(bytes(data))
    report = validate_log(p)
    assert not report.ok
    assert any("claims 1099511627776 bytes uncompressed" in problem for problem in report.problems)


def _unknown_frame(msgid: int, payload: bytes, seq: int = 7) -> bytes:
    return bytes([0xFD, len(payload), 0, 0, seq, 1, 1]) + struct.pack("<I", msgid)[:3] + payload + b"\x12\x34"


def test_frames_of_unknown_ids_keep_the_log_valid_and_say_what_they_were(tmp_path: Path) -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    p = tmp_path / "unknown.mcap"
    rec = Recorder(p, RunMetadata())
    rec.frame(Direction.RX, mav.heartbeat_encode(2, 12, 0, 0, 0).pack(mav), time.time_ns())
    for k in range(3):
        rec.frame(Direction.RX, _unknown_frame(12345, b"\x01\x02\x03", k), time.time_ns())
    rec.frame(Direction.RX, _unknown_frame(60001, b"\xaa"), time.time_ns())
    rec.close()
    report = validate_log(p)
    assert report.ok, report.describe()
    assert report.unknown_ids == {12345: 3, 60001: 1}
    assert "unknown to the dialect, kept raw: 12345 (3x), 60001 (1x)" in report.describe()


def test_recover_says_what_it_cannot_know(tmp_path: Path) -> None:
    """A file cut right after a complete chunk: no byte lost, but what the process had not yet
    written is unknowable; the report says so instead of "lost: nothing"."""
    p = tmp_path / "full.mcap"
    write_synthetic_log(p, SynthSpec(track_s=2.0))
    with open(p, "rb") as f:
        summary = make_reader(f).get_summary()
    ci = summary.chunk_indexes[-1]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(p.read_bytes()[: ci.chunk_start_offset + ci.chunk_length])
    text = recover_log(cut, tmp_path / "out.mcap").describe()
    assert "nothing but the summary" not in text
    assert "cannot be counted" in text and "at most its last 0.85 s" in text
