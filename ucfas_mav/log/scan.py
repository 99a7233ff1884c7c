"""The one walker of the MCAP record stream: reading, recovering, validating and analysing a
log all go through it.

This module alone knows the format's opcodes, the record framing (opcode u8, body length
u64, body), the bodies of the records the project reads, chunk inflation and the rules
for a damaged file (``ucfas-mav log recover`` keeps what they keep, ``analyze`` reads up
to where they stop):

* the file starts with the magic and a Header record, or it is not a log (LogError) or
  corrupt from the start;
* a record cut off by the end of the file ends the walk: *truncated* (a cut chunk's time
  span is read from its head when it is there);
* an opcode the format does not define (0x00, 0x10-0x7F) ends the walk: *corrupt*;
  private records (0x80-0xFF) are skipped;
* a complete chunk that does not inflate, fails its size or CRC check, claims more than
  :data:`MAX_CHUNK_BYTES`, or whose records overrun it, is skipped and counted; the walk
  goes on;
* any other complete record that does not parse ends the walk: *corrupt*;
* the Footer ends the walk; the closing magic must follow it.

:class:`McapFile` walks a file (:meth:`McapFile.records`, the framing; :meth:`McapFile.parsed`,
every record as an ``mcap.records`` value); the column functions (:func:`chunk_columns`,
:func:`indexed_columns`) read an inflated chunk's messages for the columnar scan, and
:func:`message_entries` lists them for the message-index check.
"""

from __future__ import annotations

import mmap
import os
import stat
import struct
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.records import Attachment, Channel, Message, Metadata, Schema

from ucfas_mav.core.errors import UcfasError

MCAP_MAGIC = b"\x89MCAP0\r\n"

OP_HEADER = 0x01
OP_FOOTER = 0x02
OP_SCHEMA = 0x03
OP_CHANNEL = 0x04
OP_MESSAGE = 0x05
OP_CHUNK = 0x06
OP_MESSAGE_INDEX = 0x07
OP_CHUNK_INDEX = 0x08
OP_ATTACHMENT = 0x09
OP_ATTACHMENT_INDEX = 0x0A
OP_STATISTICS = 0x0B
OP_METADATA = 0x0C
OP_METADATA_INDEX = 0x0D
OP_SUMMARY_OFFSET = 0x0E
OP_DATA_END = 0x0F

_NAMES = {
    OP_HEADER: "header",
    OP_FOOTER: "footer",
    OP_SCHEMA: "schema",
    OP_CHANNEL: "channel",
    OP_MESSAGE: "message",
    OP_CHUNK: "chunk",
    OP_MESSAGE_INDEX: "message_index",
    OP_CHUNK_INDEX: "chunk_index",
    OP_ATTACHMENT: "attachment",
    OP_ATTACHMENT_INDEX: "attachment_index",
    OP_STATISTICS: "statistics",
    OP_METADATA: "metadata",
    OP_METADATA_INDEX: "metadata_index",
    OP_SUMMARY_OFFSET: "summary_offset",
    OP_DATA_END: "data_end",
}

#: Largest uncompressed chunk inflated [bytes] (the recorder writes ~1 MiB chunks); a chunk
#: claiming more is corrupt (a hostile or damaged size field would allocate it).
MAX_CHUNK_BYTES = 1 << 30

#: What reading an inflated chunk's records raises when they are damaged.
CHUNK_ERRORS = (ValueError, IndexError, struct.error)

_REC = struct.Struct("<BQ")  # opcode, body length
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_CHUNK_HEAD = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed CRC
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_FOOTER = struct.Struct("<QQI")  # summary start, summary offset start, summary CRC
_FOOTER_RECORD_SIZE = _REC.size + _FOOTER.size
_INDEX_HEAD = struct.Struct("<HI")  # channel id, entries length [bytes]


class LogError(UcfasError):
    """A log that cannot be read as asked (missing, empty, not MCAP, truncated, corrupt)."""


@dataclass
class ScanReport:
    """What a walk of a file found.

    Attributes:
        footer: a valid footer and trailing magic were reached.
        bytes_total: file size [bytes].
        bytes_read: bytes up to the end of the last complete record [bytes].
        chunks: complete, intact chunks read.
        corrupt_chunks: complete chunks that failed to inflate, their size or CRC check,
            or their record walk.
        stop_reason: why the walk ended before a footer ("" when it reached one).
        truncated: the file ends inside a record.
        corrupt: the walk ended at a record that is not MCAP (an undefined opcode, no
            header, a record that does not parse).
        lost_start_ns, lost_end_ns: log-time span of a truncated chunk at the end, from
            its header (0 when unknown).
    """

    footer: bool = False
    bytes_total: int = 0
    bytes_read: int = 0
    chunks: int = 0
    corrupt_chunks: int = 0
    stop_reason: str = ""
    truncated: bool = False
    corrupt: bool = False
    lost_start_ns: int = 0
    lost_end_ns: int = 0

    @property
    def bytes_lost(self) -> int:
        return max(0, self.bytes_total - self.bytes_read)

    def describe(self) -> str:
        parts = []
        if self.stop_reason:
            parts.append(self.stop_reason)
        if self.corrupt_chunks:
            parts.append(f"{self.corrupt_chunks} corrupt chunk(s) skipped")
        if self.bytes_lost and not self.footer:
            parts.append(f"{self.bytes_lost} trailing bytes unreadable")
        return "; ".join(parts)


def require_regular_file(path: Path) -> None:
    """LogError unless ``path`` is a regular file: a FIFO, socket or device would block in
    ``open()`` or never end, a directory cannot be read."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot open: {exc.strerror or exc}") from None
    if stat.S_ISDIR(st.st_mode):
        raise LogError(f"{path}: is a directory, not a log file")
    if not stat.S_ISREG(st.st_mode):
        kind = "a FIFO" if stat.S_ISFIFO(st.st_mode) else "not a regular file"
        raise LogError(f"{path}: is {kind}, not a log file (logs are read from regular files)")


# --- record bodies ------------------------------------------------------------------------
# Each parser reads one body buf[body:end] (the file's map, or an inflated chunk) and raises
# ValueError (or struct.error) when a field overruns it or a string is not UTF-8.


def _string(buf: Any, pos: int, end: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if pos + n > end:
        raise ValueError("a string overruns its record")
    return str(buf[pos : pos + n], "utf-8"), pos + n


def _string_map(buf: Any, pos: int, end: int) -> tuple[dict[str, str], int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    stop = pos + n
    if stop > end:
        raise ValueError("a map overruns its record")
    out: dict[str, str] = {}
    while pos < stop:
        key, pos = _string(buf, pos, stop)
        out[key], pos = _string(buf, pos, stop)
    return out, stop


def _schema(buf: Any, body: int, end: int) -> Schema:
    (sid,) = _U16.unpack_from(buf, body)
    name, p = _string(buf, body + 2, end)
    encoding, p = _string(buf, p, end)
    (n,) = _U32.unpack_from(buf, p)
    if p + 4 + n > end:
        raise ValueError("the schema data overruns its record")
    return Schema(id=sid, name=name, encoding=encoding, data=bytes(buf[p + 4 : p + 4 + n]))


def _channel(buf: Any, body: int, end: int) -> Channel:
    cid, schema_id = struct.unpack_from("<HH", buf, body)
    topic, p = _string(buf, body + 4, end)
    encoding, p = _string(buf, p, end)
    metadata, _ = _string_map(buf, p, end)
    return Channel(id=cid, topic=topic, message_encoding=encoding, metadata=metadata, schema_id=schema_id)


def _message(buf: Any, body: int, end: int) -> Message:
    if end - body < _MESSAGE_HEAD.size:
        raise ValueError("a message record shorter than its head")
    cid, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(buf, body)
    return Message(
        channel_id=cid,
        log_time=log_time,
        data=bytes(buf[body + 22 : end]),
        publish_time=publish_time,
        sequence=sequence,
    )


def _metadata(buf: Any, body: int, end: int) -> Metadata:
    name, p = _string(buf, body, end)
    metadata, _ = _string_map(buf, p, end)
    return Metadata(name=name, metadata=metadata)


def _attachment(buf: Any, body: int, end: int) -> Attachment:
    log_time, create_time = struct.unpack_from("<QQ", buf, body)
    name, p = _string(buf, body + 16, end)
    media_type, p = _string(buf, p, end)
    (n,) = _U64.unpack_from(buf, p)
    if p + 8 + n + 4 > end:  # the data, then its CRC (not checked: 0 means not computed)
        raise ValueError("the attachment data overruns its record")
    return Attachment(
        create_time=create_time,
        log_time=log_time,
        name=name,
        media_type=media_type,
        data=bytes(buf[p + 8 : p + 8 + n]),
    )


_PARSERS: dict[int, Callable[[Any, int, int], object]] = {
    OP_SCHEMA: _schema,
    OP_CHANNEL: _channel,
    OP_MESSAGE: _message,
    OP_METADATA: _metadata,
    OP_ATTACHMENT: _attachment,
}
_CHUNK_PARSERS = {op: _PARSERS[op] for op in (OP_SCHEMA, OP_CHANNEL, OP_MESSAGE)}


def chunk_records(data: bytes) -> list[object]:
    """The Schema, Channel and Message records of an inflated chunk, in order (others are
    skipped). Raises ValueError or struct.error when a record overruns the chunk or does
    not parse."""
    out = []
    pos = 0
    size = len(data)
    while pos < size:
        op, length = _REC.unpack_from(data, pos)
        body = pos + 9
        pos = body + length
        if pos > size:
            raise ValueError("a record overruns its chunk")
        parse = _CHUNK_PARSERS.get(op)
        if parse is not None:
            out.append(parse(data, body, pos))
    return out


def message_entries(data: bytes) -> dict[int, list[tuple[int, int]]]:
    """(log time, record offset) of every message of an inflated chunk, per channel id:
    what the chunk's Message Index records must list. Raises ValueError or struct.error
    when a record overruns the chunk."""
    entries: dict[int, list[tuple[int, int]]] = {}
    pos = 0
    size = len(data)
    while pos < size:
        op, length = _REC.unpack_from(data, pos)
        body = pos + 9
        if op == OP_MESSAGE:
            cid, _seq, log_time, _pub = _MESSAGE_HEAD.unpack_from(data, body)
            entries.setdefault(cid, []).append((log_time, pos))
        pos = body + length
        if pos > size:
            raise ValueError("a record overruns its chunk")
    return entries


def message_index(buf: Any, body: int, end: int) -> tuple[int, np.ndarray]:
    """A Message Index record: its channel id and its (log time, offset) entries, (n, 2)
    uint64 (a copy). Raises ValueError for a malformed one."""
    cid, nbytes = _INDEX_HEAD.unpack_from(buf, body)
    if nbytes % 16 or body + 6 + nbytes > end:
        raise ValueError("malformed message index")
    entries = np.frombuffer(buf, dtype="<u8", count=nbytes // 8, offset=body + 6).reshape(-1, 2)
    return cid, entries.copy()


def chunk_columns(
    data: bytes, keep: dict[int, bool], channel: Callable[[int, str], None]
) -> tuple[int, dict[int, int], dict[int, tuple[list[int], list[bytes]]]]:
    """Every message of an inflated chunk, record by record: (messages, messages per
    channel, publish times and bytes per channel id that ``keep`` does not say False of).
    ``channel(id, topic)`` is called for each Channel record on the way (it may update
    ``keep``). Raises one of :data:`CHUNK_ERRORS` when a record overruns the chunk."""
    unpack_u64 = _U64.unpack_from
    counts: dict[int, int] = {}
    got: dict[int, tuple[list[int], list[bytes]]] = {}
    n_msg = 0
    pos = 0
    end = len(data)
    while pos < end:
        op = data[pos]
        (length,) = unpack_u64(data, pos + 1)
        body = pos + 9
        pos = body + length
        if op == OP_MESSAGE:
            cid = data[body] | (data[body + 1] << 8)
            counts[cid] = counts.get(cid, 0) + 1
            n_msg += 1
            k = keep.get(cid)
            if k is False:
                continue
            entry = got.get(cid)
            if entry is None:
                entry = got[cid] = ([], [])
            entry[0].append(unpack_u64(data, body + 14)[0])  # publish time: the host's
            entry[1].append(data[body + 22 : pos])
        elif op == OP_CHANNEL:
            record = _channel(data, body, pos)
            channel(record.id, record.topic)
    if pos != end:
        raise ValueError("a record overruns its chunk")
    return n_msg, counts, got


def indexed_columns(data: bytes, cid: int, entries: np.ndarray, times: bool) -> tuple[list[int], list[bytes]]:
    """Publish times (when ``times``, else empty) and bytes of channel ``cid``'s messages
    in an inflated chunk, through its Message Index ``entries`` (log time, offset), in
    record order. Raises one of :data:`CHUNK_ERRORS` when an entry does not point at a
    message of the channel."""
    unpack_u64 = _U64.unpack_from
    if np.any(np.diff(entries[:, 1].astype(np.int64)) < 0):
        entries = entries[np.argsort(entries[:, 1], kind="stable")]
    datas: list[bytes] = []
    append = datas.append
    lo, hi = cid & 0xFF, cid >> 8
    offsets = entries[:, 1].tolist()
    for off in offsets:
        if data[off] != OP_MESSAGE or data[off + 9] != lo or data[off + 10] != hi:
            raise ValueError("message index does not point at a message of its channel")
        (length,) = unpack_u64(data, off + 1)
        append(data[off + 31 : off + 9 + length])
    # publish times (the host's; the index holds log times, the vehicle's in lockstep logs)
    return ([unpack_u64(data, off + 23)[0] for off in offsets] if times else []), datas


@dataclass(frozen=True)
class ChunkData:
    """An inflated chunk: its messages' log-time span [ns] (from its head) and its records."""

    start_ns: int
    end_ns: int
    data: bytes


class McapFile:
    """An MCAP file, mapped read-only, walked by the rules in the module doc.

    Attributes:
        path: the file. size: its size [bytes] when opened. buf: its map.
        report: what :meth:`records` (or :meth:`parsed`) found; complete once a walk ends.

    Raises:
        LogError: missing, not a regular file, unreadable, empty or not MCAP.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        require_regular_file(path)
        try:
            f = open(path, "rb")  # noqa: SIM115 - closed below
        except FileNotFoundError:
            raise LogError(f"{path}: no such file") from None
        except IsADirectoryError:
            raise LogError(f"{path}: is a directory, not a log file") from None
        except OSError as exc:
            raise LogError(f"{path}: cannot open: {exc.strerror or exc}") from None
        with f:
            self.size = os.fstat(f.fileno()).st_size
            if self.size == 0:
                raise LogError(f"{path}: empty file")
            try:
                self.buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
            except (OSError, ValueError) as exc:  # ValueError: a file emptied meanwhile
                raise LogError(f"{path}: cannot read: {getattr(exc, 'strerror', None) or exc}") from None
        head = self.buf[: len(MCAP_MAGIC)]
        if head != MCAP_MAGIC:
            self.close()
            if MCAP_MAGIC.startswith(head):
                raise LogError(f"{path}: truncated: the file ends inside the MCAP magic ({len(head)} bytes)")
            raise LogError(f"{path}: not an MCAP file (starts with {head[:8]!r})")
        self.report = ScanReport(bytes_total=self.size, bytes_read=len(MCAP_MAGIC))
        self._zstd: Any = None

    def close(self) -> None:
        self.buf.close()

    def __enter__(self) -> McapFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- the walk ---------------------------------------------------------------------

    def _stop(self, reason: str, *, truncated: bool = False, corrupt: bool = False) -> None:
        self.report.stop_reason = reason
        self.report.truncated = truncated
        self.report.corrupt = corrupt

    def records(self) -> Iterator[tuple[int, int, int]]:
        """(opcode, body start, body end) of every complete record after the Header, in
        file order, up to the Footer (the Header, the Footer and private records are not
        given). ``report.bytes_read`` moves past a record when the walk resumes after it:
        a caller that stops at a record it cannot use leaves it unread."""
        buf, size, report = self.buf, self.size, self.report
        pos = len(MCAP_MAGIC)
        first = True
        while True:
            left = size - pos
            if left < 9:
                if left == 0:
                    self._stop("the file ends without a footer (recording not finished)")
                else:
                    self._stop(f"truncated record header at byte {pos}", truncated=True)
                return
            op, length = _REC.unpack_from(buf, pos)
            if op == 0 or 0x10 <= op < 0x80:
                self._stop(f"corrupt record (opcode 0x{op:02x}) at byte {pos}", corrupt=True)
                return
            if first and op != OP_HEADER:
                self._stop("corrupt file: no header record after the magic", corrupt=True)
                return
            body = pos + 9
            if length > size - body:
                if op == OP_CHUNK and size - body >= 16:
                    report.lost_start_ns, report.lost_end_ns = struct.unpack_from("<QQ", buf, body)
                self._stop(
                    f"truncated {_NAMES.get(op, 'record')} at byte {pos} "
                    f"({length} bytes announced, {size - body} present)",
                    truncated=True,
                )
                return
            end = body + length
            if first:
                first = False
                try:
                    _string(buf, _string(buf, body, end)[1], end)  # profile, library
                except (ValueError, struct.error) as exc:
                    self._stop(f"corrupt header record at byte {pos} ({exc})", corrupt=True)
                    return
            elif op == OP_FOOTER:
                if length < _FOOTER.size:
                    self._stop(f"corrupt footer record at byte {pos} (shorter than a footer)", corrupt=True)
                    return
                report.bytes_read = end
                if buf[end : end + len(MCAP_MAGIC)] != MCAP_MAGIC:
                    self._stop("the footer is not followed by the closing magic")
                    return
                report.bytes_read = end + len(MCAP_MAGIC)
                report.footer = True
                return
            elif op < 0x80:
                yield op, body, end
            pos = end
            report.bytes_read = pos

    def parse(self, op: int, body: int, end: int) -> object | None:
        """The Schema, Channel, Message, Metadata or Attachment record at ``body`` as its
        ``mcap.records`` value; None for other opcodes, and for a record that does not
        parse, after ending the walk as corrupt (stop walking then)."""
        parse = _PARSERS.get(op)
        if parse is None:
            return None
        try:
            return parse(self.buf, body, end)
        except (ValueError, struct.error) as exc:
            self._stop(f"corrupt {_NAMES[op]} record at byte {body - 9} ({exc})", corrupt=True)
            return None

    def parsed(self) -> Iterator[object]:
        """Every readable Schema, Channel, Message, Metadata and Attachment record in file
        order (``mcap.records`` values), chunks broken up into their records; a corrupt
        chunk is skipped and counted, the walk ends as :meth:`records` and :meth:`parse`
        say."""
        for op, body, end in self.records():
            if op == OP_CHUNK:
                chunk = self.chunk(body, end)
                if chunk is None:
                    continue
                try:
                    records = chunk_records(chunk.data)
                except (ValueError, struct.error):
                    self.report.corrupt_chunks += 1
                    continue
                self.report.chunks += 1
                yield from records
            elif op in _PARSERS:
                record = self.parse(op, body, end)
                if record is None:
                    return
                yield record

    # --- chunks ---------------------------------------------------------------------

    def inflate(self, body: int, end: int) -> ChunkData:
        """The chunk record at ``body``, inflated (zstd, lz4 or none) and checked against its
        uncompressed size and CRC. Raises ValueError saying what is wrong."""
        buf = self.buf
        try:
            t0, t1, size, crc = _CHUNK_HEAD.unpack_from(buf, body)
            compression, p = _string(buf, body + _CHUNK_HEAD.size, end)
            (n,) = _U64.unpack_from(buf, p)
        except struct.error as exc:
            raise ValueError(f"malformed chunk head ({exc})") from None
        p += 8
        if p + n > end:
            raise ValueError("the chunk's data overruns its record")
        if size > MAX_CHUNK_BYTES:
            raise ValueError(
                f"the chunk claims {size} bytes uncompressed (over {MAX_CHUNK_BYTES >> 20} MiB): not inflated"
            )
        raw = buf[p : p + n]
        try:
            if compression == "zstd":
                import zstandard

                declared = zstandard.frame_content_size(raw)  # -1: not in the frame header
                if declared >= 0 and declared != size:  # would be allocated as declared
                    raise ValueError(f"zstd: the frame holds {declared} bytes, the chunk claims {size}")
                if self._zstd is None:
                    self._zstd = zstandard.ZstdDecompressor()
                data = self._zstd.decompress(raw, max_output_size=size)
            elif compression == "lz4":
                import lz4.frame  # type: ignore[import-not-found]

                data = lz4.frame.decompress(raw)
            elif compression == "":
                data = raw
            else:
                raise ValueError(f"unknown compression {compression!r}")
        except ValueError:
            raise
        except Exception as exc:  # the codecs' own errors (zstandard.ZstdError, lz4's RuntimeError)
            raise ValueError(f"{compression}: {exc}") from None
        if len(data) != size:
            raise ValueError(f"the chunk claims {size} bytes uncompressed but holds {len(data)}")
        if crc and zlib.crc32(data) != crc:
            raise ValueError("the chunk's CRC does not match its data")
        return ChunkData(t0, t1, data)

    def chunk(self, body: int, end: int) -> ChunkData | None:
        """:meth:`inflate`, or None for a corrupt chunk (counted in the report)."""
        try:
            return self.inflate(body, end)
        except ValueError:
            self.report.corrupt_chunks += 1
            return None

    # --- random access (a finished file's summary points into it) ---------------------

    def record_at(self, pos: int) -> tuple[int, int, int]:
        """(opcode, body start, body end) of the record at byte ``pos``; ValueError when no
        complete record is there."""
        if pos < len(MCAP_MAGIC) or pos + 9 > self.size:
            raise ValueError(f"no record at byte {pos} (the file has {self.size} bytes)")
        op, length = _REC.unpack_from(self.buf, pos)
        if length > self.size - pos - 9:
            raise ValueError(f"the record at byte {pos} overruns the file")
        return op, pos + 9, pos + 9 + length

    def footer_problem(self) -> str:
        """ "" if the file ends with a footer record and the closing magic, else why not."""
        if self.size < len(MCAP_MAGIC) * 2 + _FOOTER_RECORD_SIZE:
            return "the file is too short to hold a footer"
        tail = self.buf[self.size - len(MCAP_MAGIC) - _FOOTER_RECORD_SIZE :]
        if tail[-len(MCAP_MAGIC) :] != MCAP_MAGIC:
            return "the file ends without a footer (recording not finished, or the file was cut)"
        if tail[0] != OP_FOOTER:
            return "corrupt footer"
        return ""

    def summary_crc_problem(self) -> str:
        """ "" when the footer's summary CRC matches the summary section (or is 0: not
        written); the file must have a footer (:meth:`footer_problem`)."""
        footer = self.size - len(MCAP_MAGIC) - _FOOTER_RECORD_SIZE
        summary_start, summary_offset_start, crc = _FOOTER.unpack_from(self.buf, footer + _REC.size)
        if crc == 0 or summary_start == 0:
            return ""
        actual = zlib.crc32(self.buf[summary_start:footer])
        actual = zlib.crc32(
            struct.pack("<BQQQ", OP_FOOTER, _FOOTER.size, summary_start, summary_offset_start), actual
        )
        return "" if actual == crc else f"summary CRC mismatch (footer 0x{crc:08x}, summary 0x{actual:08x})"
