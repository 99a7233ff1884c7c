"""Reading the recorder's MCAP logs: messages, control steps, raw MAVLink frames, metadata.

:func:`open_log` opens a finished file with mcap's seeking reader (summary and chunk
indexes, chunk CRCs checked). A file without a valid footer (the recording process was
killed, the disk filled up, the copy was cut short) is read by a streaming scan that
keeps every complete, intact chunk and stops at the first incomplete record; what was
lost is described in :attr:`LogFile.damage` (``ucfas-mav log recover`` writes a
finished copy). Every problem a user can meet (missing, empty, not MCAP, truncated,
corrupt) is a :class:`LogError` with a one-line message.
"""

from __future__ import annotations

import io
import json
import mmap
import os
import stat
import struct
import time
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import SeekingReader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import breakup_chunk
from mcap.summary import Summary

from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.types import StepRecord
from ucfas_mav.log import schemas
from ucfas_mav.log.format import TOPIC_RAW, TOPIC_STEP, Direction, RunMetadata, step_from_dict

MCAP_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_RECORD_SIZE = 1 + 8 + 8 + 8 + 4


class LogError(UcfasError):
    """A log that cannot be read as asked (missing, empty, not MCAP, truncated, corrupt)."""


@dataclass(frozen=True)
class ChannelInfo:
    """One channel (topic) of a log.

    Attributes:
        id: MCAP channel id.
        topic: topic name.
        message_encoding: ``json`` for every channel this project writes.
        schema_name, schema_encoding: the channel's schema (``""`` when it has none).
        schema_data: the schema text (bytes).
        message_count: messages on the channel.
    """

    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_count: int


@dataclass(frozen=True)
class LogMessage:
    """One message. Times are host wall times [ns since epoch]: ``log_time_ns`` as indexed
    (non-decreasing per channel), ``publish_time_ns`` exactly as the caller stamped it."""

    topic: str
    channel_id: int
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes

    def json(self) -> Any:
        """The message decoded from JSON (non-finite floats stay strings: see ucfas_mav.log.schemas)."""
        return json.loads(self.data)


@dataclass(frozen=True)
class RawFrame:
    """One recorded MAVLink frame.

    Attributes:
        direction: RX (received by the recording host) or TX (sent by it).
        host_time_ns: host time of the send/receive [ns since epoch] (the MCAP publish time).
        raw: the frame, byte-exact.
        msgid, name, sysid, compid, seq: its header (name ``""`` if unknown to the dialect).
        log_time_ns: its MCAP log time [ns]: the host time, or in a lockstep log the vehicle's
            clock anchored to the host's (:data:`ucfas_mav.log.format.CLOCK_METADATA`); the
            flight's own pace either way.
    """

    direction: Direction
    host_time_ns: int
    raw: bytes
    msgid: int
    name: str
    sysid: int
    compid: int
    seq: int
    log_time_ns: int = 0


@dataclass(frozen=True)
class DecodedMessage:
    """One message of a ``/mavlink/{rx,tx}/<NAME>`` topic.

    ``fields`` are the JSON fields (with ``_sysid``, ``_compid``, ``_seq``); non-finite
    floats are the strings ``"NaN"``, ``"Infinity"``, ``"-Infinity"``.
    """

    direction: Direction
    name: str
    host_time_ns: int
    fields: dict[str, Any]


@dataclass
class ScanReport:
    """What a streaming scan of a file found.

    Attributes:
        footer: a valid footer and trailing magic were reached.
        bytes_total: file size [bytes].
        bytes_read: bytes up to the end of the last complete record [bytes].
        chunks: complete, intact chunks read.
        corrupt_chunks: complete chunks whose data failed to decompress or its CRC check.
        stop_reason: why the scan ended before a footer ("" when it reached one).
        lost_start_ns, lost_end_ns: log-time span of a truncated chunk at the end, from
            its header (0 when unknown).
    """

    footer: bool = False
    bytes_total: int = 0
    bytes_read: int = 0
    chunks: int = 0
    corrupt_chunks: int = 0
    stop_reason: str = ""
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


@dataclass
class StepArrays:
    """All ``/ucfas/step`` records of a log as numpy arrays (N steps; vectors are (N, 3)).

    Attributes:
        step: step counter. phase: flight phase names (str array).
        log_time_ns: host time of each step [ns] (setpoint sent).
        time_s: vehicle time of the state [s].
        position_ned_m, velocity_ned_mps, euler_rad, rates_frd_radps: state.
        reference_time_s, reference_position_ned_m, reference_velocity_ned_mps,
        reference_acceleration_ned_mps2, reference_jerk_ned_mps3, reference_snap_ned_mps4,
        reference_yaw_rad, reference_yaw_rate_radps, reference_yaw_accel_radps2: reference.
        thrust_n [N], torque_frd_nm [N m]: command. limits: ``Limit`` bit sets.
        error_position_ned_m [m], error_yaw_rad [rad]: state minus reference (yaw wrapped).
        state_received_ns, setpoint_sent_ns [ns]; latency_s, compute_s, state_age_s [s].
        diagnostics: numeric diagnostics by name ((N,) or (N, k) float; NaN where a step
            has none).
    """

    step: np.ndarray
    phase: np.ndarray
    log_time_ns: np.ndarray
    time_s: np.ndarray
    position_ned_m: np.ndarray
    velocity_ned_mps: np.ndarray
    euler_rad: np.ndarray
    rates_frd_radps: np.ndarray
    reference_time_s: np.ndarray
    reference_position_ned_m: np.ndarray
    reference_velocity_ned_mps: np.ndarray
    reference_acceleration_ned_mps2: np.ndarray
    reference_jerk_ned_mps3: np.ndarray
    reference_snap_ned_mps4: np.ndarray
    reference_yaw_rad: np.ndarray
    reference_yaw_rate_radps: np.ndarray
    reference_yaw_accel_radps2: np.ndarray
    thrust_n: np.ndarray
    torque_frd_nm: np.ndarray
    limits: np.ndarray
    error_position_ned_m: np.ndarray
    error_yaw_rad: np.ndarray
    state_received_ns: np.ndarray
    setpoint_sent_ns: np.ndarray
    latency_s: np.ndarray
    compute_s: np.ndarray
    state_age_s: np.ndarray
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.step.shape[0])


# --- streaming scan -----------------------------------------------------------------

_SKIPPED_OPCODES = {
    Opcode.MESSAGE_INDEX,
    Opcode.CHUNK_INDEX,
    Opcode.ATTACHMENT_INDEX,
    Opcode.METADATA_INDEX,
    Opcode.STATISTICS,
    Opcode.SUMMARY_OFFSET,
    Opcode.DATA_END,
}


def _read_magic(f: BinaryIO, path: Path) -> None:
    head = f.read(len(MCAP_MAGIC))
    if len(head) == 0:
        raise LogError(f"{path}: empty file")
    if head != MCAP_MAGIC:
        if MCAP_MAGIC.startswith(head):
            raise LogError(f"{path}: truncated: the file ends inside the MCAP magic ({len(head)} bytes)")
        raise LogError(f"{path}: not an MCAP file (starts with {head[:8]!r})")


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


def scan_records(path: Path, report: ScanReport) -> Iterator[object]:
    """Every readable record of ``path`` in file order, chunks broken up into their records.

    Complete chunks whose data is corrupt are skipped and counted; the scan stops at the
    first incomplete or malformed record (recorded in ``report``) or at the footer.

    Raises:
        LogError: the file is missing, not a regular file, empty or not MCAP.
    """
    require_regular_file(path)
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed in finally (generator)
    except FileNotFoundError:
        raise LogError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise LogError(f"{path}: is a directory, not a log file") from None
    except OSError as exc:
        raise LogError(f"{path}: cannot open: {exc.strerror or exc}") from None
    try:
        report.bytes_total = os.fstat(f.fileno()).st_size
        _read_magic(f, path)
        pos = len(MCAP_MAGIC)
        report.bytes_read = pos
        first = True
        while True:
            head = f.read(9)
            if len(head) < 9:
                report.stop_reason = (
                    "the file ends without a footer (recording not finished)"
                    if len(head) == 0
                    else f"truncated record header at byte {pos}"
                )
                return
            opcode, length = struct.unpack("<BQ", head)
            if opcode == 0 or 0x10 <= opcode < 0x80:
                report.stop_reason = f"corrupt record (opcode 0x{opcode:02x}) at byte {pos}"
                return
            if length > report.bytes_total - pos - 9:
                if opcode == Opcode.CHUNK:
                    partial = f.read(16)
                    if len(partial) == 16:
                        report.lost_start_ns, report.lost_end_ns = struct.unpack("<QQ", partial)
                report.stop_reason = (
                    f"truncated {Opcode(opcode).name.lower() if opcode < 0x10 else 'record'} at byte {pos} "
                    f"({length} bytes announced, {report.bytes_total - pos - 9} present)"
                )
                return
            body = f.read(length)
            try:
                record = _parse_record(opcode, body)
            except Exception as exc:
                if opcode == Opcode.CHUNK:
                    report.corrupt_chunks += 1
                    pos += 9 + length
                    report.bytes_read = pos
                    continue
                report.stop_reason = f"corrupt {Opcode(opcode).name.lower()} record at byte {pos} ({exc})"
                return
            if first:
                first = False
                if not isinstance(record, Header):
                    report.stop_reason = "corrupt file: no header record after the magic"
                    return
            pos += 9 + length
            if isinstance(record, Footer):
                tail = f.read(len(MCAP_MAGIC))
                if tail != MCAP_MAGIC:
                    report.bytes_read = pos
                    report.stop_reason = "the footer is not followed by the closing magic"
                    return
                report.bytes_read = pos + len(MCAP_MAGIC)
                report.footer = True
                return
            report.bytes_read = pos
            if isinstance(record, list):
                report.chunks += 1
                yield from record
            elif record is not None:
                yield record
    finally:
        f.close()


def _parse_record(opcode: int, body: bytes) -> object:
    if opcode in _SKIPPED_OPCODES or opcode >= 0x80:
        return None
    stream = ReadDataStream(io.BytesIO(body))
    if opcode == Opcode.CHUNK:
        return breakup_chunk(Chunk.read(stream), validate_crc=True)
    if opcode == Opcode.HEADER:
        return Header.read(stream)
    if opcode == Opcode.FOOTER:
        return Footer.read(stream)
    if opcode == Opcode.SCHEMA:
        return Schema.read(stream)
    if opcode == Opcode.CHANNEL:
        return Channel.read(stream)
    if opcode == Opcode.MESSAGE:
        return Message.read(stream, len(body))
    if opcode == Opcode.METADATA:
        return Metadata.read(stream)
    if opcode == Opcode.ATTACHMENT:
        return Attachment.read(stream)
    return None


def _check_footer(path: Path) -> str:
    """ "" if the file ends with a footer and the closing magic, else why not."""
    size = path.stat().st_size
    if size < len(MCAP_MAGIC) * 2 + _FOOTER_RECORD_SIZE:
        return "the file is too short to hold a footer"
    with open(path, "rb") as f:
        f.seek(size - len(MCAP_MAGIC) - _FOOTER_RECORD_SIZE)
        tail = f.read()
    if tail[-len(MCAP_MAGIC) :] != MCAP_MAGIC:
        return "the file ends without a footer (recording not finished, or the file was cut)"
    if tail[0] != Opcode.FOOTER:
        return "corrupt footer"
    return ""


# --- the columnar scan -----------------------------------------------------------------------

_OP_CHANNEL = 0x04
_OP_MESSAGE = 0x05
_OP_CHUNK = 0x06
_OP_MESSAGE_INDEX = 0x07
_OP_METADATA = 0x0C
_OP_DATA_END = 0x0F
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_REC = struct.Struct("<BQ")
_CHUNK_HEAD = struct.Struct("<QQQI")


def _read_str(buf: bytes | mmap.mmap, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    return bytes(buf[pos : pos + n]).decode("utf-8", "replace"), pos + n


def _read_map(buf: bytes | mmap.mmap, pos: int) -> tuple[dict[str, str], int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    end = pos + n
    out: dict[str, str] = {}
    while pos < end:
        k, pos = _read_str(buf, pos)
        v, pos = _read_str(buf, pos)
        out[k] = v
    return out, end


class TopicScan:
    """One pass over an MCAP file, keeping the messages of wanted topics chunk by chunk
    (the fast columnar path analysis reads logs through; use :func:`scan_topics`).

    ``sink(topic, publish_times, datas)`` is called once per chunk (and at the end for
    messages outside chunks) per wanted topic that had messages, with the messages' bytes
    in file order; ``publish_times`` [ns] (the host's send/receive times) is None unless
    ``wants_times(topic)``. Only wanted channels are touched, through each chunk's Message
    Index records when they are intact (record by record otherwise).

    Attributes (after :meth:`run`):
        topics: topic of every channel id seen.
        metadata: every metadata record by name (records of one name merged in file order).
        messages: messages in the file (every topic). counts: the same per channel id.
        start_ns, end_ns: first and last message log time [ns] (None without messages).
        finished: the data section ended (DataEnd record reached).
        truncated: the file ends inside a record.
        corrupt_chunks: chunks that failed to decompress, their CRC or their record walk.
    """

    def __init__(
        self,
        wanted: Callable[[str], bool],
        wants_times: Callable[[str], bool],
        sink: Callable[[str, list[int] | None, list[bytes]], None],
    ) -> None:
        self.wanted = wanted
        self.wants_times = wants_times
        self.sink = sink
        self.topics: dict[int, str] = {}
        self._keep: dict[int, bool] = {}
        self._counts = [0] * 65536
        self.metadata: dict[str, dict[str, str]] = {}
        self.messages = 0
        self.truncated = False
        self.finished = False
        self.corrupt_chunks = 0
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        # messages of channels whose Channel record has not been seen yet: cid -> (times, datas)
        self._orphans: dict[int, tuple[list[int], list[bytes]]] = {}
        # messages outside chunks: cid -> (times, datas)
        self._loose: dict[int, tuple[list[int], list[bytes]]] = {}
        # the last chunk read, waiting for its Message Index records: (data, start, end, index)
        self._open: tuple[bytes, int, int, dict[int, np.ndarray]] | None = None

    @property
    def counts(self) -> dict[int, int]:
        """Messages per channel id."""
        return {cid: n for cid, n in enumerate(self._counts) if n}

    def _channel(self, buf: bytes | mmap.mmap, pos: int) -> None:
        (cid,) = _U16.unpack_from(buf, pos)
        topic, _ = _read_str(buf, pos + 4)
        self.topics[cid] = topic
        self._keep[cid] = self.wanted(topic)

    def _span(self, t0: int, t1: int) -> None:
        self.start_ns = t0 if self.start_ns is None else min(self.start_ns, t0)
        self.end_ns = t1 if self.end_ns is None else max(self.end_ns, t1)

    def _chunk_records(self, data: bytes) -> tuple[int, dict[int, tuple[list[int], list[bytes]]]]:
        """Messages of wanted (or not yet known) channels in one decompressed chunk."""
        unpack_u64 = _U64.unpack_from
        counts: dict[int, int] = {}
        keep = self._keep
        got: dict[int, tuple[list[int], list[bytes]]] = {}
        n_msg = 0
        pos = 0
        end = len(data)
        while pos < end:
            op = data[pos]
            (length,) = unpack_u64(data, pos + 1)
            body = pos + 9
            pos = body + length
            if op == _OP_MESSAGE:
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
            elif op == _OP_CHANNEL:
                self._channel(data, body)
        if pos != end:
            raise ValueError("a record overruns its chunk")
        for cid, n in counts.items():
            self._counts[cid] += n
        return n_msg, got

    def _chunk(self, buf: mmap.mmap, body: int) -> None:
        """Decompress a chunk; its messages are taken when its Message Index records are read."""
        self._finish_chunk()
        try:
            t0, t1, usize, ucrc = _CHUNK_HEAD.unpack_from(buf, body)
            comp, p = _read_str(buf, body + 28)
            (clen,) = _U64.unpack_from(buf, p)
            p += 8
            raw = buf[p : p + clen]
            if comp == "zstd":
                import zstandard

                data = zstandard.ZstdDecompressor().decompress(raw, max_output_size=usize)
            elif comp == "lz4":
                import lz4.frame  # type: ignore[import-not-found]

                data = lz4.frame.decompress(raw)
            elif comp == "":
                data = bytes(raw)
            else:
                raise ValueError(f"unknown compression {comp!r}")
            if len(data) != usize or (ucrc and zlib.crc32(data) != ucrc):
                raise ValueError("chunk size or CRC mismatch")
        except Exception:  # a damaged chunk: count it, go on with the next
            self.corrupt_chunks += 1
            return
        self._open = (data, t0, t1, {})

    def _message_index(self, buf: mmap.mmap, body: int) -> None:
        if self._open is None:
            return
        (cid,) = _U16.unpack_from(buf, body)
        (nbytes,) = _U32.unpack_from(buf, body + 2)
        entries = np.frombuffer(buf, dtype="<u8", count=nbytes // 8, offset=body + 6).reshape(-1, 2)
        self._open[3][cid] = entries.copy()

    def _finish_chunk(self, trust_index: bool = True) -> None:
        """Take the messages of the open chunk: through its Message Index records when every
        channel in it is known (only wanted channels are touched), else record by record."""
        if self._open is None:
            return
        data, t0, t1, index = self._open
        self._open = None
        got = None
        if trust_index and index and all(cid in self._keep for cid in index):
            try:
                n_msg, got = self._indexed_records(data, index)
            except (ValueError, IndexError, struct.error):
                got = None
        try:
            if got is None:
                n_msg, got = self._chunk_records(data)
        except (ValueError, IndexError, struct.error):
            self.corrupt_chunks += 1
            return
        if n_msg:
            self.messages += n_msg
            self._span(t0, t1)
        self._deliver(got)

    def _indexed_records(
        self, data: bytes, index: dict[int, np.ndarray]
    ) -> tuple[int, dict[int, tuple[list[int], list[bytes]]]]:
        unpack_u64 = _U64.unpack_from
        got: dict[int, tuple[list[int], list[bytes]]] = {}
        n_msg = 0
        counts = dict.fromkeys(index, 0)
        for cid, entries in index.items():
            counts[cid] = len(entries)
            n_msg += len(entries)
            if not self._keep[cid] or not len(entries):
                continue
            if np.any(np.diff(entries[:, 1].astype(np.int64)) < 0):
                entries = entries[np.argsort(entries[:, 1], kind="stable")]
            datas = []
            append = datas.append
            lo, hi = cid & 0xFF, cid >> 8
            offsets = entries[:, 1].tolist()
            for off in offsets:
                if data[off] != _OP_MESSAGE or data[off + 9] != lo or data[off + 10] != hi:
                    raise ValueError("message index does not point at a message of its channel")
                (length,) = unpack_u64(data, off + 1)
                append(data[off + 31 : off + 9 + length])
            # publish times (the host's; the index holds log times, the vehicle's in lockstep logs)
            timed = self.wants_times(self.topics[cid])
            times = [unpack_u64(data, off + 23)[0] for off in offsets] if timed else []
            got[cid] = (times, datas)
        for cid, n in counts.items():  # counted only once the whole chunk is taken
            self._counts[cid] += n
        return n_msg, got

    def _deliver(self, got: dict[int, tuple[list[int], list[bytes]]]) -> None:
        for cid, (times, datas) in got.items():
            k = self._keep.get(cid)
            if k is None:  # Channel record not seen yet (it may be in the summary section)
                old = self._orphans.setdefault(cid, ([], []))
                old[0].extend(times)
                old[1].extend(datas)
            elif k:
                topic = self.topics[cid]
                self.sink(topic, times if self.wants_times(topic) else None, datas)

    def _top_message(self, buf: mmap.mmap, body: int, nxt: int) -> None:
        (cid,) = _U16.unpack_from(buf, body)
        (log_time,) = _U64.unpack_from(buf, body + 6)
        (publish_time,) = _U64.unpack_from(buf, body + 14)
        self._counts[cid] += 1
        self.messages += 1
        self._span(log_time, log_time)
        if self._keep.get(cid) is not False:
            entry = self._loose.setdefault(cid, ([], []))
            entry[0].append(publish_time)
            entry[1].append(bytes(buf[body + 22 : nxt]))

    def run(self, path: Path, progress: Callable[[float, int], None] | None = None) -> None:
        """Scan the file; raises :class:`LogError` for a file that is not MCAP."""
        size = path.stat().st_size
        if size == 0:
            raise LogError(f"{path}: empty file")
        with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
            if size < len(MCAP_MAGIC) or buf[: len(MCAP_MAGIC)] != MCAP_MAGIC:
                raise LogError(f"{path}: not an MCAP file (bad magic)")
            pos = len(MCAP_MAGIC)
            last = 0.0
            while pos + 9 <= size:
                op, length = _REC.unpack_from(buf, pos)
                if not 0x01 <= op <= 0x10:
                    raise LogError(f"{path}: corrupt MCAP (unknown record opcode {op:#x} at byte {pos})")
                body = pos + 9
                nxt = body + length
                if nxt > size:
                    self.truncated = True
                    break
                if op == _OP_MESSAGE_INDEX:
                    self._message_index(buf, body)
                    pos = nxt
                    continue
                self._finish_chunk()
                if op == _OP_CHUNK:
                    self._chunk(buf, body)
                elif op == _OP_MESSAGE:
                    self._top_message(buf, body, nxt)
                elif op == _OP_CHANNEL:
                    self._channel(buf, body)
                elif op == _OP_METADATA:
                    name, p = _read_str(buf, body)
                    record, _ = _read_map(buf, p)  # several records of a name merge in file order
                    self.metadata.setdefault(name, {}).update(record)
                elif op == _OP_DATA_END:
                    self.finished = True
                    if self._orphans:  # the summary section may hold their Channel records
                        self._summary_channels(buf, nxt, size)
                    break
                pos = nxt
                if progress is not None:
                    now = time.monotonic()
                    if now - last > 0.1:
                        last = now
                        progress(pos / size, self.messages)
            # a cut may have left the last chunk's index incomplete: read that chunk itself
            self._finish_chunk(trust_index=not self.truncated)
        if self._loose:
            self._deliver(self._loose)
        if self._orphans:
            orphans, self._orphans = self._orphans, {}
            self._deliver(orphans)  # still unknown channels are dropped
        if progress is not None:
            progress(1.0, self.messages)

    def _summary_channels(self, buf: mmap.mmap, pos: int, end: int) -> None:
        while pos + 9 <= end:
            op, length = _REC.unpack_from(buf, pos)
            if pos + 9 + length > end:
                break
            if op == _OP_CHANNEL:
                self._channel(buf, pos + 9)
            pos += 9 + length


def scan_topics(
    path: str | Path,
    wanted: Callable[[str], bool],
    sink: Callable[[str, list[int] | None, list[bytes]], None],
    *,
    wants_times: Callable[[str], bool] | None = None,
    progress: Callable[[float, int], None] | None = None,
) -> TopicScan:
    """Scan ``path`` once, handing the messages of wanted topics to ``sink`` chunk by chunk
    (see :class:`TopicScan`); ``progress(fraction of the file read, messages so far)`` is
    called now and then.

    Raises:
        LogError: missing, not a regular file, empty, not MCAP, or unreadable.
    """
    p = Path(path)
    require_regular_file(p)
    scan = TopicScan(wanted, wants_times or (lambda _topic: False), sink)
    try:
        scan.run(p, progress)
    except OSError as exc:
        raise LogError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    except ValueError as exc:  # mmap of a file emptied meanwhile, etc.
        raise LogError(f"{p}: unreadable: {exc}") from exc
    return scan


# --- the log file -------------------------------------------------------------------


class LogFile:
    """An opened log. Use :func:`open_log`.

    Attributes:
        path: the file.
        finished: the file has a valid footer and summary (read with the seeking reader).
        damage: what could not be read ("" for an intact finished file).
        scan: the streaming scan's report (None for a finished file read by the seeking reader).
        metadata: every metadata record by name (``run``, ``summary``, ...).
        run: the ``run`` metadata as :class:`RunMetadata`, or None.
        attachments: (name, media type, data) of every attachment.
        channels: the channels, in id order.
    """

    def __init__(self, path: Path, *, allow_unfinished: bool = True) -> None:
        self.path = path
        self.scan: ScanReport | None = None
        self.damage = ""
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: list[tuple[str, str, bytes]] = []
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._counts: dict[int, int] = {}
        self._start_ns = 0
        self._end_ns = 0
        self._file: BinaryIO | None = None
        self._reader: SeekingReader | None = None

        require_regular_file(path)
        with open(path, "rb") as f:
            _read_magic(f, path)
        reason = _check_footer(path)
        if not reason:
            try:
                self._open_seeking()
            except LogError:
                raise
            except Exception as exc:  # a corrupt summary: fall back to the scan
                self._close_file()
                reason = f"unreadable summary ({type(exc).__name__}: {exc})"
        self.finished = not reason
        if reason:
            self._open_scanning()
            if self.scan is not None and self.scan.footer and not self.scan.corrupt_chunks:
                self.damage = reason  # intact data, broken summary
            else:
                self.damage = self.scan.describe() if self.scan else reason
            if not allow_unfinished:
                raise LogError(
                    f"{path}: truncated or unfinished MCAP ({self.damage}); "
                    f"'ucfas-mav log recover {path}' writes a readable copy"
                )
        run = self.metadata.get("run")
        config_toml = next(
            (data.decode(errors="replace") for n, _m, data in self.attachments if n == "config.toml"), None
        )
        self.run = RunMetadata.from_record(run, config_toml) if run is not None else None

    # --- opening ------------------------------------------------------------------

    def _open_seeking(self) -> None:
        self._file = open(self.path, "rb")  # noqa: SIM115 - closed by close()
        reader = SeekingReader(self._file, validate_crcs=True)
        summary = reader.get_summary()
        if summary is None:
            raise ValueError("the footer has no summary section")
        if not summary.chunk_indexes and summary.statistics and summary.statistics.message_count:
            raise ValueError("the summary has no chunk index")
        self._reader = reader
        self._schemas = dict(summary.schemas)
        self._channels = dict(summary.channels)
        stats = summary.statistics
        if stats is not None:
            self._counts = dict(stats.channel_message_counts)
            self._start_ns = stats.message_start_time
            self._end_ns = stats.message_end_time
        for record in reader.iter_metadata():  # several records of a name merge in file order
            self.metadata.setdefault(record.name, {}).update(record.metadata)
        for record in reader.iter_attachments():
            self.attachments.append((record.name, record.media_type, bytes(record.data)))

    def _open_scanning(self) -> None:
        report = ScanReport()
        counts: dict[int, int] = {}
        start = end = None
        for record in scan_records(self.path, report):
            if isinstance(record, Message):
                counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                t = record.log_time
                if start is None or t < start:
                    start = t
                if end is None or t > end:
                    end = t
            elif isinstance(record, Schema):
                self._schemas[record.id] = record
            elif isinstance(record, Channel):
                self._channels[record.id] = record
            elif isinstance(record, Metadata):  # several records of a name merge in file order
                self.metadata.setdefault(record.name, {}).update(record.metadata)
            elif isinstance(record, Attachment):
                self.attachments.append((record.name, record.media_type, bytes(record.data)))
        self.scan = report
        self._counts = counts
        self._start_ns = start or 0
        self._end_ns = end or 0

    # --- queries ------------------------------------------------------------------

    @property
    def channels(self) -> list[ChannelInfo]:
        out = []
        for cid, ch in sorted(self._channels.items()):
            schema = self._schemas.get(ch.schema_id)
            out.append(
                ChannelInfo(
                    id=cid,
                    topic=ch.topic,
                    message_encoding=ch.message_encoding,
                    schema_name=schema.name if schema else "",
                    schema_encoding=schema.encoding if schema else "",
                    schema_data=bytes(schema.data) if schema else b"",
                    message_count=self._counts.get(cid, 0),
                )
            )
        return out

    @property
    def summary(self) -> Summary | None:
        """The MCAP summary section of a finished file (None for a scanned one)."""
        return self._reader.get_summary() if self._reader is not None else None

    @property
    def topics(self) -> list[str]:
        return [c.topic for c in self.channels]

    @property
    def message_count(self) -> int:
        return sum(self._counts.values())

    @property
    def start_time_ns(self) -> int:
        """First message log time [ns] (0 if no messages)."""
        return self._start_ns

    @property
    def end_time_ns(self) -> int:
        """Last message log time [ns] (0 if no messages)."""
        return self._end_ns

    def iter_messages(self, topics: Iterable[str] | str | None = None) -> Iterator[LogMessage]:
        """Messages in file order (write order: log time is non-decreasing per channel).

        Raises:
            LogError: a chunk is corrupt (finished files; an unfinished file's corrupt
                chunks were skipped and counted in :attr:`damage`).
        """
        if isinstance(topics, str):
            topics = [topics]
        wanted = None if topics is None else set(topics)
        if self._reader is not None:
            yield from self._iter_seeking(wanted)
            return
        ids = None if wanted is None else {cid for cid, ch in self._channels.items() if ch.topic in wanted}
        channels = self._channels
        for record in scan_records(self.path, ScanReport()):
            if isinstance(record, Message):
                if ids is not None and record.channel_id not in ids:
                    continue
                channel = channels.get(record.channel_id)
                if channel is None:
                    continue
                yield LogMessage(
                    channel.topic,
                    record.channel_id,
                    record.log_time,
                    record.publish_time,
                    record.sequence,
                    record.data,
                )
            elif isinstance(record, Channel):
                channels.setdefault(record.id, record)

    def _iter_seeking(self, wanted: set[str] | None) -> Iterator[LogMessage]:
        assert self._reader is not None
        try:
            for _schema, channel, message in self._reader.iter_messages(
                topics=None if wanted is None else sorted(wanted), log_time_order=False
            ):
                yield LogMessage(
                    channel.topic,
                    channel.id,
                    message.log_time,
                    message.publish_time,
                    message.sequence,
                    message.data,
                )
        except LogError:
            raise
        except Exception as exc:
            raise LogError(f"{self.path}: corrupt data ({type(exc).__name__}: {exc})") from None

    def iter_steps(self) -> Iterator[StepRecord]:
        """Every ``/ucfas/step`` record, in order.

        Raises:
            LogError: a step message is malformed, or a chunk is corrupt.
        """
        for message in self.iter_messages(TOPIC_STEP):
            try:
                yield step_from_dict(message.json())
            except (KeyError, ValueError, TypeError) as exc:
                raise LogError(
                    f"{self.path}: malformed step record at {message.log_time_ns} ns: {exc}"
                ) from None

    def steps_arrays(self) -> StepArrays:
        """Every step as numpy arrays (see :class:`StepArrays`)."""
        rows = []
        for message in self.iter_messages(TOPIC_STEP):
            try:
                rows.append((message.log_time_ns, message.json()))
            except ValueError as exc:
                raise LogError(f"{self.path}: malformed step record: {exc}") from None
        try:
            return _steps_arrays(rows)
        except (KeyError, ValueError, TypeError) as exc:
            raise LogError(f"{self.path}: malformed step record: {exc}") from None

    def iter_frames(self, direction: Direction | None = None) -> Iterator[RawFrame]:
        """Every raw MAVLink frame (``/mavlink/raw``) in order, optionally of one direction."""
        import base64

        want = None if direction is None else direction.value
        for message in self.iter_messages(TOPIC_RAW):
            try:
                d = message.json()
                if want is not None and d["dir"] != want:
                    continue
                yield RawFrame(
                    direction=Direction(d["dir"]),
                    host_time_ns=message.publish_time_ns,
                    raw=base64.b64decode(d["frame_b64"], validate=True),
                    msgid=int(d["msgid"]),
                    name=str(d["name"]),
                    sysid=int(d["sysid"]),
                    compid=int(d["compid"]),
                    seq=int(d["seq"]),
                    log_time_ns=message.log_time_ns,
                )
            except (KeyError, ValueError, TypeError) as exc:
                raise LogError(
                    f"{self.path}: malformed raw frame at {message.log_time_ns} ns: {exc}"
                ) from None

    def iter_decoded(
        self, direction: Direction | None = None, names: Iterable[str] | None = None
    ) -> Iterator[DecodedMessage]:
        """Messages of the decoded topics ``/mavlink/{rx,tx}/<NAME>``, in order."""
        dirs = ("rx", "tx") if direction is None else (direction.value,)
        name_set = None if names is None else set(names)
        topics = []
        for topic in self.topics:
            parts = topic.split("/")
            if (
                len(parts) == 4
                and parts[1] == "mavlink"
                and parts[2] in dirs
                and (name_set is None or parts[3] in name_set)
            ):
                topics.append(topic)
        if not topics:
            return
        for message in self.iter_messages(topics):
            _, _, d, name = message.topic.split("/")
            yield DecodedMessage(Direction(d), name, message.publish_time_ns, message.json())

    def close(self) -> None:
        self._close_file()

    def _close_file(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
        self._reader = None

    def __enter__(self) -> LogFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_log(path: str | Path, *, allow_unfinished: bool = True) -> LogFile:
    """Open a log for reading.

    Args:
        path: the MCAP file.
        allow_unfinished: read a file without a valid footer by the streaming scan
            (complete chunks only) instead of raising.

    Raises:
        LogError: missing, empty, not MCAP, or (``allow_unfinished=False``) unfinished.
    """
    return LogFile(Path(path), allow_unfinished=allow_unfinished)


# --- step arrays --------------------------------------------------------------------

_VEC_STATE = ("position_ned_m", "velocity_ned_mps", "euler_rad", "rates_frd_radps")
_VEC_REF = (
    "position_ned_m",
    "velocity_ned_mps",
    "acceleration_ned_mps2",
    "jerk_ned_mps3",
    "snap_ned_mps4",
)
_SCALAR_REF = ("time_s", "yaw_rad", "yaw_rate_radps", "yaw_accel_radps2")


def _num(value: Any) -> float:
    return schemas.decode_float(value) if value is not None else np.nan


def _vec(values: Any) -> list[float]:
    return [_num(v) for v in values]


def _steps_arrays(rows: list[tuple[int, dict[str, Any]]]) -> StepArrays:
    n = len(rows)
    f8 = np.float64

    def scalars(get: Any) -> np.ndarray:
        return np.array([_num(get(d)) for _, d in rows], dtype=f8) if n else np.zeros(0)

    def vectors(get: Any) -> np.ndarray:
        return np.array([_vec(get(d)) for _, d in rows], dtype=f8).reshape(n, 3)

    def ints(get: Any) -> np.ndarray:
        return np.array([int(get(d)) for _, d in rows], dtype=np.int64)

    diagnostics: dict[str, np.ndarray] = {}
    keys: dict[str, int] = {}
    for _, d in rows:
        diag = d.get("diagnostics")
        if isinstance(diag, dict):
            for key, value in diag.items():
                if key in keys:
                    continue
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    keys[key] = 0
                elif (
                    isinstance(value, list)
                    and value
                    and all(isinstance(v, (int, float, str)) and not isinstance(v, bool) for v in value)
                ):
                    keys[key] = len(value)
    for key, width in keys.items():
        shape = (n,) if width == 0 else (n, width)
        arr = np.full(shape, np.nan)
        for i, (_, d) in enumerate(rows):
            diag = d.get("diagnostics")
            if not isinstance(diag, dict) or key not in diag:
                continue
            value = diag[key]
            try:
                if width == 0:
                    arr[i] = _num(value)
                elif isinstance(value, list) and len(value) == width:
                    arr[i] = _vec(value)
            except (ValueError, TypeError):
                continue
        diagnostics[key] = arr

    return StepArrays(
        step=ints(lambda d: d["step"]),
        phase=np.array([str(d["phase"]) for _, d in rows], dtype=str),
        log_time_ns=np.array([t for t, _ in rows], dtype=np.int64),
        time_s=scalars(lambda d: d["state"]["time_s"]),
        **{k: vectors(lambda d, k=k: d["state"][k]) for k in _VEC_STATE},
        **{f"reference_{k}": vectors(lambda d, k=k: d["reference"][k]) for k in _VEC_REF},
        **{f"reference_{k}": scalars(lambda d, k=k: d["reference"][k]) for k in _SCALAR_REF},
        thrust_n=scalars(lambda d: d["command"]["thrust_n"]),
        torque_frd_nm=vectors(lambda d: d["command"]["torque_frd_nm"]),
        limits=ints(lambda d: d["limits"]),
        error_position_ned_m=vectors(lambda d: d["error"]["position_ned_m"]),
        error_yaw_rad=scalars(lambda d: d["error"]["yaw_rad"]),
        state_received_ns=ints(lambda d: d["timing"]["state_received_ns"]),
        setpoint_sent_ns=ints(lambda d: d["timing"]["setpoint_sent_ns"]),
        latency_s=scalars(lambda d: d["timing"]["latency_s"]),
        compute_s=scalars(lambda d: d["timing"]["compute_s"]),
        state_age_s=scalars(lambda d: d["timing"]["state_age_s"]),
        diagnostics=diagnostics,
    )
