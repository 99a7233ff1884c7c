"""One MCAP walker behind read, recover, validate and analyze (``ucfas_mav.log.scan``): a
damaged file gets the same account from each tool (the chunk each skips, the byte where
each stops), and the walker's rules hold on records other writers leave (private records,
undefined opcodes, a malformed Message Index, a cut record header). Real files written by
the recorder, damaged the way a crash or a bad disk does."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import StreamReader, breakup_chunk
from support.synthetic_log import SynthSpec, write_synthetic_log

from ucfas_mav.analysis.run import analyze
from ucfas_mav.log.reader import LogError, open_log
from ucfas_mav.log.tools import recover_log, validate_log


@pytest.fixture(scope="module")
def chunked(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished log of many small chunks (the recorder's thread writer, flushing every batch)."""
    path = tmp_path_factory.mktemp("scan") / "chunked.mcap"
    write_synthetic_log(path, SynthSpec(track_s=3.0, flush_interval_s=0.0, writer="thread"))
    assert len(_chunk_indexes(path)) >= 6
    return path


def _chunk_indexes(path: Path) -> list:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)


def _messages_per_chunk(path: Path) -> list[int]:
    """Messages in each chunk, in file order, by mcap's own stream reader (the oracle)."""
    with open(path, "rb") as f:
        chunks = [r for r in StreamReader(f, emit_chunks=True).records if isinstance(r, Chunk)]
    return [sum(isinstance(r, Message) for r in breakup_chunk(c)) for c in chunks]


def _header_end(data: bytes) -> int:
    """Offset just past the Header record (right after the magic)."""
    op, length = struct.unpack_from("<BQ", data, 8)
    assert op == 0x01
    return 8 + 9 + length


def _analysis(path: Path) -> dict:
    d = analyze(path, settle_s=1.0).to_dict()
    d.pop("analysis_s")
    d.pop("log")
    return d


def test_a_damaged_chunk_is_the_same_chunk_to_every_tool(chunked: Path, tmp_path: Path) -> None:
    """Bytes flipped inside one chunk of a finished log: validate's message-index check
    names that chunk and no other, recover and analyze skip it alone and keep the same
    messages, and the scanning reader of a copy cut after it skips it too."""
    cis = _chunk_indexes(chunked)
    per_chunk = _messages_per_chunk(chunked)
    assert len(per_chunk) == len(cis)
    k = 2
    target = cis[k]
    data = bytearray(chunked.read_bytes())
    middle = target.chunk_start_offset + target.chunk_length // 2
    data[middle : middle + 8] = bytes(b ^ 0x5A for b in data[middle : middle + 8])
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    total = sum(per_chunk)
    kept = total - per_chunk[k]

    report = validate_log(damaged)
    index_problems = [p for p in report.problems if "message-index check" in p or "message index" in p]
    where = f"chunk at byte {target.chunk_start_offset}: unreadable for the message-index check"
    assert len(index_problems) == 1 and index_problems[0].startswith(where), report.describe()
    assert report.checked["message_indexes"] == sum(len(c.message_index_offsets) for c in cis) - len(
        target.message_index_offsets
    )

    recovered = recover_log(damaged, tmp_path / "recovered.mcap")
    assert recovered.scan.corrupt_chunks == 1 and recovered.scan.chunks == len(cis) - 1
    assert recovered.total_messages == kept
    assert validate_log(tmp_path / "recovered.mcap").ok

    analysed = analyze(damaged, settle_s=1.0)
    assert analysed.corrupt_chunks == 1 and analysed.messages == kept
    assert analysed.truncated is False and analysed.finished is True

    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bytes(data[: cis[k + 1].chunk_start_offset]))
    with open_log(cut) as log:
        assert not log.finished and log.scan is not None
        assert log.scan.corrupt_chunks == 1 and log.scan.chunks == k
        assert log.message_count == sum(per_chunk[:k]) == sum(1 for _ in log.iter_messages())
        assert "1 corrupt chunk(s) skipped" in log.damage
    assert recover_log(cut, tmp_path / "cut_recovered.mcap").total_messages == sum(per_chunk[:k])
    assert analyze(cut, settle_s=1.0).messages == sum(per_chunk[:k])


def test_private_records_are_skipped_by_every_tool(chunked: Path, tmp_path: Path) -> None:
    """Records of the private opcodes 0x80-0xFF (another writer's extensions) are skipped:
    the reader, recover and analyze give what they give without them."""
    cis = _chunk_indexes(chunked)
    plain_data = chunked.read_bytes()[: cis[4].chunk_start_offset]
    plain = tmp_path / "plain.mcap"
    plain.write_bytes(plain_data)
    private = struct.pack("<BQ", 0x80, 5) + b"hello"
    at = cis[2].chunk_start_offset
    odd_data = plain_data[: _header_end(plain_data)] + private + plain_data[_header_end(plain_data) : at]
    odd_data += struct.pack("<BQ", 0xFE, 0) + plain_data[at:]
    odd = tmp_path / "private.mcap"
    odd.write_bytes(odd_data)
    with open_log(plain) as a, open_log(odd) as b:
        assert b.message_count == a.message_count > 0
        assert [(m.topic, m.data) for m in b.iter_messages()] == [
            (m.topic, m.data) for m in a.iter_messages()
        ]
        assert b.scan is not None and a.scan is not None and b.scan.chunks == a.scan.chunks == 4
    ours = recover_log(odd, tmp_path / "r1.mcap")
    assert ours.messages == recover_log(plain, tmp_path / "r2.mcap").messages
    assert _analysis(odd) == _analysis(plain)


def test_an_undefined_opcode_stops_every_tool_at_the_same_byte(chunked: Path, tmp_path: Path) -> None:
    """A record of an opcode MCAP does not define (0x10-0x7F) between two chunks: the reader
    and recover keep everything before it and stop there, analyze refuses the file."""
    cis = _chunk_indexes(chunked)
    data = bytearray(chunked.read_bytes())
    at = cis[3].chunk_start_offset
    data[at] = 0x42
    bad = tmp_path / "opcode.mcap"
    bad.write_bytes(bytes(data[: cis[5].chunk_start_offset]))
    before = sum(_messages_per_chunk(chunked)[:3])
    with open_log(bad) as log:
        assert log.scan is not None and log.scan.bytes_read == at and log.scan.chunks == 3
        assert log.message_count == before
        assert f"corrupt record (opcode 0x42) at byte {at}" in log.damage
    recovered = recover_log(bad, tmp_path / "r.mcap")
    assert recovered.scan.bytes_read == at and recovered.total_messages == before
    with pytest.raises(LogError, match=f"corrupt MCAP .*opcode 0x42.* at byte {at}"):
        analyze(bad)


def test_a_malformed_message_index_is_read_around(chunked: Path, tmp_path: Path) -> None:
    """A Message Index whose entries are not whole (log time, offset) pairs: analyze reads
    that chunk record by record (the same result), validate reports the index."""
    ci = _chunk_indexes(chunked)[1]
    channel, offset = min(ci.message_index_offsets.items(), key=lambda kv: kv[1])
    data = bytearray(chunked.read_bytes())
    (n,) = struct.unpack_from("<I", data, offset + 9 + 2)
    assert n >= 16
    struct.pack_into("<I", data, offset + 9 + 2, n - 8)  # half an entry short
    bad = tmp_path / "index.mcap"
    bad.write_bytes(bytes(data))
    report = validate_log(bad)
    where = f"chunk at byte {ci.chunk_start_offset}"
    problem = f"{where}: no message index record of channel {channel} at byte {offset}"
    assert problem in report.problems, report.describe()
    assert _analysis(bad) == _analysis(chunked)


def test_a_cut_record_header_is_a_truncation_to_every_tool(chunked: Path, tmp_path: Path) -> None:
    """A file that ends 5 bytes into a record header (the writer died mid-write): the
    reader, recover and analyze all call it truncated and keep the chunks before it."""
    cis = _chunk_indexes(chunked)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(chunked.read_bytes()[: cis[3].chunk_start_offset + 5])
    before = sum(_messages_per_chunk(chunked)[:3])
    with open_log(cut) as log:
        assert log.scan is not None and log.scan.truncated and log.scan.bytes_lost == 5
        assert "truncated record header" in log.damage and log.message_count == before
    recovered = recover_log(cut, tmp_path / "r.mcap")
    assert recovered.scan.truncated and recovered.total_messages == before
    analysed = analyze(cut, settle_s=1.0)
    assert analysed.truncated is True and analysed.messages == before
