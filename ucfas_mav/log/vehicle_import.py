"""Autopilot logs into MCAP: PX4 ULog (``.ulg``), MAVLink telemetry logs (``.tlog``) and
ArduPilot DataFlash logs (``.bin``), as JSON channels with JSON schemas that Foxglove,
PlotJuggler and the analysis read.

Topics:

* ULog (read by pyulog): one topic per uORB topic and instance, ``/px4/<topic>`` (instance
  0) or ``/px4/<topic>/<multi_id>``, each message the topic's fields with array fields
  (``q[0]`` ... ``q[3]``) folded into lists, floats in their shortest round-trip form at
  their own width (a float32 reads back as the same float32); the log's text messages on
  ``/foxglove/log`` (``foxglove.Log``); log time = the message's ``timestamp`` [us since boot].
* tlog (8-byte big-endian host time [us since the Unix epoch] before each MAVLink frame,
  as pymavlink's ``mavlogfile`` writes it): the frames decoded with pymavlink's dialect by
  the project's codec (:mod:`ucfas_mav.log.schemas`) on the project's own decoded topics,
  by the system that sent each frame (a tlog does not record which side sent it, so the
  side is judged from the file's heartbeats, :func:`tlog_side`): ``/mavlink/rx/<NAME>`` for
  the vehicle's frames (the system of the first autopilot HEARTBEAT), ``/mavlink/tx/<NAME>``
  for a ground station's (HEARTBEAT type ``MAV_TYPE_GCS``, or system 255 without a
  heartbeat), ``/mavlink/sys<ID>/<NAME>`` for any other system (a SiK telemetry radio,
  system 51, with its RADIO_STATUS and RADIO; a companion computer or another vehicle
  with a system id of its own); each frame byte-exact on ``/mavlink/raw`` too, ``tx`` for
  the ground station's and ``rx`` for all others' (the recording host received them; so
  ``log validate`` cross-checks the decoding against pymavlink and ``log export --tlog``
  gives the frames back); frames with a bad CRC are counted and skipped; log time = the
  tlog's host time (held where it steps back).
* DataFlash (read by pymavlink's ``DFReader``): one topic per message type,
  ``/ardupilot/<TYPE>``, each message its fields as ``DFReader`` scales them; ``MSG`` text
  also on ``/foxglove/log``; log time = ``TimeUS`` [us since boot] (the previous one for
  messages without it).

Every output has the metadata records ``import`` (source file, format, sizes, tool versions)
and ``clock`` (``log_time`` ``vehicle`` for ULog and DataFlash, ``host`` for tlog). Non-finite
floats are written as the strings ``"NaN"``, ``"Infinity"``, ``"-Infinity"`` (as everywhere in
the project's logs: see :mod:`ucfas_mav.log.schemas`).
"""

from __future__ import annotations

import array
import binascii
import math
import os
import re
import struct
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from mcap.writer import CompressionType, Writer

from ucfas_mav.core.errors import UcfasError
from ucfas_mav.log import schemas
from ucfas_mav.log._mcap_sink import MessageSink
from ucfas_mav.log.format import (
    CLOCK_METADATA,
    PROFILE,
    TOPIC_LOG,
    TOPIC_RAW,
    Direction,
    collect_versions,
    decoded_topic,
    other_system_topic,
)
from ucfas_mav.mavlink import codec

__all__ = [
    "FORMATS", "ImportReport", "VehicleLogError", "detect_format", "import_log", "tlog_frames", "tlog_side",
]

#: Formats by name, with the file suffixes that select them.
FORMATS: dict[str, tuple[str, ...]] = {"ulog": (".ulg", ".ulog"), "tlog": (".tlog",), "dataflash": (".bin",)}

_ULOG_MAGIC = b"ULog\x01\x12\x35"
_DATAFLASH_HEAD = b"\xa3\x95"
_MAV_AUTOPILOT_INVALID = 8  # MAV_AUTOPILOT enum, mavlink/message_definitions/v1.0/minimal.xml
_MAV_TYPE_GCS = 6  # MAV_TYPE enum, minimal.xml
#: The system id ground stations take by default (MAVProxy, Mission Planner, QGroundControl).
_GCS_SYSTEM = 255
_HEARTBEAT = 0


class VehicleLogError(UcfasError):
    """An autopilot log cannot be imported (unknown format, unreadable, nothing in it)."""


@dataclass(frozen=True)
class ImportReport:
    """What an import wrote.

    Attributes:
        source: the autopilot log.
        output: the MCAP file written.
        format: ``"ulog"``, ``"tlog"`` or ``"dataflash"``.
        record_count: the autopilot log's records imported (tlog frames, ULog samples and text
            lines, DataFlash messages).
        message_count: MCAP messages written (all topics; a tlog frame is two: raw and decoded).
        topic_counts: messages per topic.
        skipped_count: records not imported (tlog: bad CRC, unknown id, garbage bytes).
        start_ns, end_ns: first and last log time [ns] (the log's clock: see ``clock``).
        clock: ``"vehicle"`` (time since boot) or ``"host"`` (the tlog's Unix time).
        elapsed_s: wall time of the import [s].
    """

    source: Path
    output: Path
    format: str
    record_count: int
    message_count: int
    topic_counts: dict[str, int]
    skipped_count: int
    start_ns: int
    end_ns: int
    clock: str
    elapsed_s: float

    @property
    def rate_recordps(self) -> float:
        """Autopilot-log records imported per second of wall time."""
        return self.record_count / self.elapsed_s if self.elapsed_s > 0 else math.inf

    def describe(self) -> str:
        """Human-readable summary (a few lines)."""
        span = (self.end_ns - self.start_ns) / 1e9 if self.message_count else 0.0
        lines = [
            f"imported {self.source} ({self.format}) -> {self.output}",
            f"  {self.record_count} records as {self.message_count} messages on {len(self.topic_counts)} "
            f"topics, {span:.1f} s of {self.clock} time, in {self.elapsed_s:.2f} s "
            f"({self.rate_recordps:,.0f} records/s)",
        ]
        if self.skipped_count:
            lines.append(f"  {self.skipped_count} records skipped (bad CRC, unknown message or garbage)")
        return "\n".join(lines)


def detect_format(path: Path) -> str:
    """The format of an autopilot log, from its first bytes (then its suffix for tlog).

    Raises:
        VehicleLogError: not a ULog, DataFlash or tlog file.
    """
    with open(path, "rb") as f:
        head = f.read(16)
    if head.startswith(_ULOG_MAGIC[:4]):
        return "ulog"
    if head.startswith(_DATAFLASH_HEAD):
        return "dataflash"
    if len(head) >= 9 and head[8] in (0xFD, 0xFE):
        return "tlog"
    raise VehicleLogError(f"{path}: not a PX4 ULog, ArduPilot DataFlash or MAVLink tlog file")


class _Out:
    """An MCAP file of JSON channels, written through the recorder's fast message sink."""

    def __init__(self, path: Path, clock: str, record: dict[str, str]) -> None:
        self.stream = open(path, "wb")  # noqa: SIM115 - closed in finish/abort
        self.writer = Writer(self.stream, chunk_size=8 * 1024 * 1024, compression=CompressionType.ZSTD)
        self.writer.start(profile=PROFILE, library=f"ucfas-mav {collect_versions().get('ucfas-mav', '')}")
        self.writer.add_metadata("import", record)
        self.writer.add_metadata(CLOCK_METADATA, {"log_time": clock, "publish_time": clock})
        self.sink = MessageSink(self.writer)
        self.channels: dict[str, int] = {}
        self.schema_ids: dict[str, int] = {}

    def channel(self, topic: str, schema_name: str, schema: dict[str, Any]) -> int:
        cid = self.channels.get(topic)
        if cid is None:
            self.sink.sync()  # the Writer's own calls come after the buffered messages
            sid = self.schema_ids.get(schema_name)
            if sid is None:
                sid = self.schema_ids[schema_name] = self.writer.register_schema(
                    schema_name, "jsonschema", schemas.schema_bytes(schema)
                )
            cid = self.channels[topic] = self.writer.register_channel(topic, "json", sid)
            self.sink.channel(cid)
        return cid

    def log_line(self, t_ns: int, level: int, text: str, name: str) -> None:
        cid = self.channel(TOPIC_LOG, "foxglove.Log", schemas.FOXGLOVE_LOG)
        sec, nsec = divmod(max(0, t_ns), 1_000_000_000)
        message = {"timestamp": {"sec": sec, "nsec": nsec}, "level": level, "message": text,
                   "name": name, "file": "", "line": 0}
        self.sink.add(cid, t_ns, orjson.dumps(message), t_ns)

    def finish(self) -> dict[str, int]:
        self.sink.sync()
        counts = {topic: self.sink.counts[cid] for topic, cid in self.channels.items()}
        self.writer.finish()
        self.stream.close()
        return counts

    def abort(self) -> None:
        self.stream.close()


# --- ULog -----------------------------------------------------------------------------

_ULOG_INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1), "uint8_t": (0, 2**8 - 1), "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1), "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1), "uint64_t": (0, 2**64 - 1), "char": (-(2**7), 2**7 - 1),
}


def _ulog_element_schema(type_str: str) -> dict[str, Any]:
    if type_str in ("float", "double"):
        return dict(schemas.FLOAT_SCHEMA)
    if type_str == "bool":  # pyulog reads a bool as int8
        return {"type": "integer", "minimum": 0, "maximum": 1}
    lo, hi = _ULOG_INT_RANGES.get(type_str, (None, None))
    out: dict[str, Any] = {"type": "integer"}
    if lo is not None:
        out.update(minimum=lo, maximum=hi)
    return out


def _split_array(name: str) -> tuple[str, int] | None:
    if name.endswith("]") and "[" in name:
        base, _, index = name[:-1].rpartition("[")
        if index.isdigit():
            return base, int(index)
    return None


_NUMPY_JSON = orjson.OPT_SERIALIZE_NUMPY


def _json_tokens(values: np.ndarray) -> list[bytes]:
    """The JSON text of each sample of a field: one per element of a 1-D column, the
    comma-separated elements (no brackets) of each row of a 2-D one. Floats in their
    shortest round-trip form at their own width (a float32 as float32), non-finite ones as
    strings; one ``orjson`` call per column (a per-sample dict costs several times more)."""
    if values.shape[0] == 0:
        return []
    if values.dtype.kind not in "biuf":  # char: its byte values
        values = values.view(np.uint8) if values.dtype.itemsize == 1 else values.astype(np.int64)
    values = np.ascontiguousarray(values)
    text = orjson.dumps(values, option=_NUMPY_JSON)
    if values.dtype.kind == "f" and not np.isfinite(values).all():
        if np.isinf(values).any():
            rows = [schemas.dumps(v) for v in values.tolist()]
            return rows if values.ndim == 1 else [r[1:-1] for r in rows]
        text = text.replace(b"null", b'"NaN"')  # orjson writes NaN as null; numbers hold no null
    if values.ndim == 1:
        return text[1:-1].split(b",")
    return text[2:-2].split(b"],[")


def _ulog_fields(data: Any) -> tuple[bytes, list[list[bytes]], dict[str, Any]]:
    """A topic's message template (``%s`` per field), the JSON text of each field's samples
    and the JSON schema properties, in the ULog format's field order, array fields
    (``q[0]`` ... ``q[3]``) folded into lists."""
    parts: list[bytes] = []
    columns: list[list[bytes]] = []
    properties: dict[str, Any] = {}
    arrays: dict[str, list[tuple[int, str, str]]] = {}
    order: list[tuple[str, str | None]] = []  # (JSON name, the scalar's field name or None: an array)
    for fd in data.field_data:
        split = _split_array(fd.field_name)
        if split is None:
            order.append((fd.field_name, fd.field_name))
            properties[fd.field_name] = dict(_ulog_element_schema(fd.type_str), description=fd.type_str)
            continue
        base, index = split
        if base not in arrays:
            arrays[base] = []
            order.append((base, None))
        arrays[base].append((index, fd.field_name, fd.type_str))
    for name, scalar in order:
        key = orjson.dumps(name)
        if scalar is not None:
            parts.append(key + b":%s")
            columns.append(_json_tokens(data.data[scalar]))
            continue
        elements = sorted(arrays[name])
        type_str = elements[0][2]
        parts.append(key + b":[%s]")
        columns.append(_json_tokens(np.column_stack([data.data[f] for _, f, _ in elements])))
        properties[name] = {
            "type": "array",
            "items": _ulog_element_schema(type_str),
            "minItems": len(elements),
            "maxItems": len(elements),
            "description": f"{type_str}[{len(elements)}]",
        }
    template = b"{" + b",".join(parts) + b"}"  # ULog field names are C identifiers: no "%"
    return template, columns, properties


def _ulog_level(raw_level: int) -> int:
    """A ULog logging level (syslog 0-7, stored as the ASCII digit) as a foxglove.Log level."""
    level = raw_level - 48 if raw_level >= 48 else raw_level
    if level <= 2:
        return 5  # emergency, alert, critical: FATAL
    return {3: 4, 4: 3, 5: 2, 6: 2}.get(level, 1)  # error, warning, notice, info; debug


def _import_ulog(source: Path, out_path: Path) -> tuple[_Out, int, int]:
    from pyulog import ULog  # a runtime dependency, imported only here (import cost)
    from pyulog.core import ULogException

    try:
        ulog = ULog(str(source))
    except (ULogException, struct.error, ValueError, IndexError) as exc:
        raise VehicleLogError(f"{source}: not a readable ULog file ({exc})") from None
    info = {  # char[N] values keep their NUL padding in pyulog
        k: str(v).rstrip("\x00") for k, v in ulog.msg_info_dict.items() if isinstance(v, (str, int, float))
    }
    record = _import_record(source, "ulog")
    record["vehicle_info"] = orjson.dumps(info).decode()
    record["initial_parameters"] = orjson.dumps(
        {k: schemas.encode_float(float(v)) for k, v in ulog.initial_parameters.items()}
    ).decode()
    out = _Out(out_path, "vehicle", record)
    records = 0
    try:
        for data in sorted(ulog.data_list, key=lambda d: (d.name, d.multi_id)):
            template, columns, properties = _ulog_fields(data)
            topic = f"/px4/{data.name}" + (f"/{data.multi_id}" if data.multi_id else "")
            schema = {
                "$schema": schemas.JSON_SCHEMA_DIALECT,
                "title": f"px4.{data.name}",
                "description": f"PX4 uORB topic {data.name} from a ULog; timestamp in us since boot",
                "type": "object",
                "properties": properties,
            }
            cid = out.channel(topic, f"px4.{data.name}", schema)
            times_ns = (data.data["timestamp"].astype(np.int64) * 1000).tolist()
            add = out.sink.add
            for t_ns, row in zip(times_ns, zip(*columns, strict=True), strict=True):
                add(cid, t_ns, template % row, t_ns)
            records += len(times_ns)
        for m in sorted(ulog.logged_messages, key=lambda m: m.timestamp):
            out.log_line(int(m.timestamp) * 1000, _ulog_level(int(m.log_level)), m.message, "px4")
            records += 1
    except BaseException:
        out.abort()
        raise
    return out, records, 0


# --- tlog -----------------------------------------------------------------------------

_TLOG_STAMP = struct.Struct(">Q")


#: Offsets from the start byte of header fields in a MAVLink 1 and a MAVLink 2 frame (the
#: latter has its incompat and compat flags before them).
_SEQ_AT, _SYS_AT, _COMP_AT = (2, 4), (3, 5), (4, 6)


def _header_field(u8: np.ndarray, starts: np.ndarray, v2: np.ndarray, at: tuple[int, int]) -> np.ndarray:
    """A one-byte header field (``at``: its MAVLink 1 and 2 offsets) of each frame at ``starts``
    (``v2``: which are MAVLink 2)."""
    return u8[starts + np.where(v2, at[1], at[0])]


def _msgids(u8: np.ndarray, starts: np.ndarray, v2: np.ndarray) -> np.ndarray:
    """The message id of each frame at ``starts``: 24 bits at byte 7 of MAVLink 2, byte 5 of 1."""
    b7, b8, b9 = (u8[starts + k].astype(np.int64) for k in (7, 8, 9))
    return np.where(v2, b7 | (b8 << 8) | (b9 << 16), u8[starts + 5].astype(np.int64))


def _crc_ok(u8: np.ndarray, starts: np.ndarray) -> np.ndarray:
    """Whether each whole frame at ``starts`` (offsets into ``u8``) has a right CRC: the
    MAVLink X.25 CRC (``mavlink/pymavlink/mavcrc.py``) over the bytes after the start byte and
    the message's CRC_EXTRA, computed for all frames of a length at once; False for a
    message id unknown to the dialect."""
    n = len(starts)
    ok = np.zeros(n, dtype=bool)
    if n == 0:
        return ok
    v2 = u8[starts] == 0xFD
    mlen = u8[starts + 1].astype(np.int64)
    msgid = _msgids(u8, starts, v2)
    covered = np.where(v2, 9, 5) + mlen  # bytes after the start byte up to the payload's end
    crc_at = starts + 1 + covered
    wire = u8[crc_at].astype(np.uint32) | (u8[crc_at + 1].astype(np.uint32) << 8)
    extra = np.zeros(n, dtype=np.uint32)
    known = np.zeros(n, dtype=bool)
    for mid in np.unique(msgid).tolist():
        spec = codec.message_spec(int(mid))
        if spec is not None:
            sel = msgid == mid
            extra[sel] = spec.crc_extra
            known[sel] = True
    order = np.argsort(covered, kind="stable")
    bounds = np.flatnonzero(np.diff(covered[order])) + 1
    for group in np.split(order, bounds):
        length = int(covered[group[0]])
        block = u8[(starts[group] + 1)[:, None] + np.arange(length)].astype(np.uint32)
        crc = np.full(len(group), 0xFFFF, dtype=np.uint32)
        for k in range(length + 1):
            tmp = (block[:, k] if k < length else extra[group]) ^ (crc & 0xFF)
            tmp = (tmp ^ (tmp << 4)) & 0xFF
            crc = (crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)
        ok[group] = crc == wire[group]
    return ok & known


_STRUCT_TO_NUMPY = {"B": "u1", "b": "i1", "H": "<u2", "h": "<i2", "I": "<u4", "i": "<i4",
                    "Q": "<u8", "q": "<i8", "f": "<f4", "d": "<f8"}


@cache
def _numeric_layout(msgid: int) -> tuple[np.dtype, bytes, tuple[tuple[int, int, int], ...]] | None:
    """For a message without strings: the numpy dtype of its (zero-padded) payload, one
    entry per element of the unpacked tuple, the JSON template of its fields (``%s`` each,
    then ``_sysid``, ``_compid``, ``_seq``) and its layout; None for a message with strings."""
    spec = codec.message_spec(msgid)
    if spec is None or spec.has_string:
        return None
    formats: list[str] = []
    for count, char in re.findall(r"(\d*)([a-zA-Z?])", spec.unpacker.format.lstrip("<>=!@")):
        if char not in _STRUCT_TO_NUMPY:
            return None
        formats += [_STRUCT_TO_NUMPY[char]] * (int(count) if count else 1)
    dtype = np.dtype({"names": [f"e{i}" for i in range(len(formats))], "formats": formats})
    if dtype.itemsize != spec.unpacker.size:
        return None
    parts = [orjson.dumps(f.name) + (b":[%s]" if kind == 2 else b":%s") for f, (_, _, kind) in
             zip(spec.fields, spec.layout, strict=True)]
    parts += [b'"_sysid":%s', b'"_compid":%s', b'"_seq":%s']
    return dtype, b"{" + b",".join(parts) + b"}", spec.layout


def _decode_batch(u8: np.ndarray, starts: np.ndarray, msgid: int) -> list[bytes] | None:
    """The decoded JSON of many whole, CRC-checked frames of message ``msgid`` at once, byte
    for byte what :func:`~ucfas_mav.log.schemas.frame_json` gives each (numbers through
    ``orjson`` as doubles, non-finite ones as strings); None for a message with strings."""
    layout = _numeric_layout(msgid)
    if layout is None:
        return None
    dtype, template, fields = layout
    v2 = u8[starts] == 0xFD
    mlen = u8[starts + 1].astype(np.int64)
    size = dtype.itemsize
    cols = np.arange(size)
    index = (starts + np.where(v2, 10, 6))[:, None] + cols
    keep = cols < np.minimum(mlen, size)[:, None]  # MAVLink 2 trims trailing zero bytes
    payload = np.where(keep, u8[np.where(keep, index, 0)], 0).astype(np.uint8)
    rows = payload.view(dtype).reshape(len(starts))
    columns: list[list[bytes]] = []
    for start, count, kind in fields:
        if kind == 2:
            block = np.column_stack([rows[f"e{start + k}"] for k in range(count)])
        else:
            block = rows[f"e{start}"]
        if block.dtype.kind == "f":
            block = block.astype(np.float64)
        columns.append(_json_tokens(block))
    for at in (_SYS_AT, _COMP_AT, _SEQ_AT):
        columns.append(_json_tokens(_header_field(u8, starts, v2, at)))
    return [template % row for row in zip(*columns, strict=True)]


def _tlog_frames(buf: bytes) -> Iterator[tuple[int, int, int]]:
    """(host time [us], frame start, frame end) of each whole MAVLink frame after its tlog
    stamp; bytes that are not a stamp and a frame are skipped to the next plausible one
    (yielded as ``(-1, start, end)`` so the caller counts them)."""
    n = len(buf)
    pos = 0
    unpack = _TLOG_STAMP.unpack_from
    while pos + 8 + 8 <= n:
        magic = buf[pos + 8]
        if magic == 0xFD:
            end = pos + 8 + 12 + buf[pos + 9] + (13 if buf[pos + 10] & 0x01 else 0)
        elif magic == 0xFE:
            end = pos + 8 + 8 + buf[pos + 9]
        else:
            nxt = _next_frame(buf, pos + 1)
            yield -1, pos, nxt
            pos = nxt
            continue
        if end > n:
            yield -1, pos, n
            return
        yield unpack(buf, pos)[0], pos + 8, end
        pos = end
    if pos < n:
        yield -1, pos, n


def tlog_frames(buf: bytes) -> Iterator[tuple[int, int, int]]:
    """(host time [us since the Unix epoch], frame start, frame end) of each whole MAVLink frame
    of a tlog's bytes; ``(-1, start, end)`` for bytes that are no stamp and frame (skipped)."""
    return _tlog_frames(buf)


def _checked_frames(buf: bytes) -> tuple[list[int], list[tuple[int, int]], int]:
    """The tlog's frames with a right CRC, each after its stamp, found a byte at a time past
    anything else: (host times [us], (start, end) spans, runs of bytes skipped)."""
    stamps: list[int] = []
    spans: list[tuple[int, int]] = []
    skipped = 0
    junk = False
    n = len(buf)
    pos = 0
    unpack = _TLOG_STAMP.unpack_from
    crc_ok = codec.frame_crc_ok  # one frame at a time: numpy's per-call cost is ~1 ms
    while pos + 8 + 8 <= n:
        magic = buf[pos + 8]
        end = -1
        if magic == 0xFD:
            end = pos + 8 + 12 + buf[pos + 9] + (13 if buf[pos + 10] & 0x01 else 0)
        elif magic == 0xFE:
            end = pos + 8 + 8 + buf[pos + 9]
        if 0 < end <= n and crc_ok(buf[pos + 8:end]):
            stamps.append(unpack(buf, pos)[0])
            spans.append((pos + 8, end))
            pos = end
            junk = False
            continue
        if not junk:
            skipped += 1
            junk = True
        pos += 1
    if pos < n and not junk:
        skipped += 1
    return stamps, spans, skipped


def _next_frame(buf: bytes, start: int) -> int:
    """The next offset whose 9th byte is a MAVLink start byte (a resynchronisation)."""
    candidates = [i for i in (buf.find(b"\xfd", start + 8), buf.find(b"\xfe", start + 8)) if i >= 0]
    return min(candidates) - 8 if candidates else len(buf)


def _raw_frames_json(
    buf: bytes, u8: np.ndarray, starts: np.ndarray, spans: list[tuple[int, int]], msgid: np.ndarray,
    sysid: np.ndarray, rx: np.ndarray, v2: np.ndarray,
) -> list[bytes]:
    """The ``/mavlink/raw`` message (:data:`~ucfas_mav.log.schemas.RAW_FRAME_SCHEMA`) of each
    whole frame: its header fields and its bytes in base64, the numbers a column at a time."""
    b2a = binascii.b2a_base64
    b64 = np.empty(len(spans), dtype=object)
    b64[:] = [b2a(buf[s:e], newline=False) for s, e in spans]
    out = np.empty(len(spans), dtype=object)
    keys = (msgid << 9) | (sysid << 1) | rx
    for key in np.unique(keys).tolist():
        where = np.flatnonzero(keys == key)
        mid, sid, direction = key >> 9, (key >> 1) & 0xFF, "rx" if key & 1 else "tx"
        name = codec.message_spec(mid).name
        template = (
            f'{{"dir":"{direction}","msgid":{mid},"name":"{name}","sysid":{sid},'
            '"compid":%s,"seq":%s,"len":%s,"frame_b64":"%s"}'
        ).encode()
        v2_w, starts_w = v2[where], starts[where]
        columns = (_json_tokens(_header_field(u8, starts_w, v2_w, _COMP_AT)),
                   _json_tokens(_header_field(u8, starts_w, v2_w, _SEQ_AT)),
                   _json_tokens(u8[starts_w + 1]), b64[where].tolist())
        out[where] = [template % row for row in zip(*columns, strict=True)]
    return out.tolist()


def _vehicle_system(buf: bytes) -> int | None:
    """The system id of the first autopilot HEARTBEAT (not a GCS or companion's)."""
    for stamp, start, end in _tlog_frames(buf):
        if stamp < 0 or codec.header_values(buf[start:end])[1] != _HEARTBEAT:
            continue
        raw = buf[start:end]
        if not codec.frame_crc_ok(raw):
            continue
        try:
            fields = schemas.decode_frame(raw).fields
        except codec.FrameDecodeError:
            continue
        if fields.get("autopilot") != _MAV_AUTOPILOT_INVALID:
            return int(fields["_sysid"])
    return None


def tlog_side(sysid: int, vehicle: int | None, heartbeat_type: int | None) -> str:
    """Where a tlog's frames from system ``sysid`` go: ``"tx"`` for a ground station
    (its HEARTBEAT type is ``MAV_TYPE_GCS``, or it is system 255 and sends no heartbeat),
    ``"rx"`` for the vehicle (``vehicle``, the system of the first autopilot HEARTBEAT; every
    system that is not a ground station when there is none), else ``"sys<ID>"``: a system
    of its own (a SiK radio injects RADIO_STATUS as system 51, ``'3'``; a companion computer,
    another vehicle). ``heartbeat_type``: the ``type`` of the system's first HEARTBEAT, None
    without one."""
    if heartbeat_type == _MAV_TYPE_GCS or (heartbeat_type is None and sysid == _GCS_SYSTEM):
        return "tx"
    if vehicle is None or sysid == vehicle:
        return "rx"
    return f"sys{sysid}"


def _tlog_sides(
    sysid: np.ndarray, msgid: np.ndarray, frame: Callable[[int], bytes], vehicle: int | None
) -> dict[int, str]:
    """:func:`tlog_side` of every system with a checked frame (``sysid``, ``msgid`` per frame;
    ``frame(i)`` the bytes of frame ``i``), from each system's first HEARTBEAT."""
    hb = np.flatnonzero(msgid == _HEARTBEAT)
    systems, first = np.unique(sysid[hb], return_index=True)
    types: dict[int, int] = {}
    for system, i in zip(systems.tolist(), hb[first].tolist(), strict=True):
        try:
            types[system] = int(schemas.decode_frame(frame(i)).fields["type"])
        except (codec.FrameDecodeError, KeyError, TypeError, ValueError):
            continue
    return {s: tlog_side(s, vehicle, types.get(s)) for s in np.unique(sysid).tolist()}


def _import_tlog(source: Path, out_path: Path) -> tuple[_Out, int, int]:
    buf = source.read_bytes()
    vehicle = _vehicle_system(buf)
    record = _import_record(source, "tlog")
    record["vehicle_system"] = "" if vehicle is None else str(vehicle)
    stamps: list[int] = []
    spans: list[tuple[int, int]] = []
    skipped = 0
    for stamp, start, end in _tlog_frames(buf):
        if stamp < 0:
            skipped += 1
        else:
            stamps.append(stamp)
            spans.append((start, end))
    u8 = np.frombuffer(buf, dtype=np.uint8)
    starts = np.array([s for s, _ in spans], dtype=np.int64)
    good = np.flatnonzero(_crc_ok(u8, starts))
    skipped += len(spans) - len(good)
    if len(good) < len(spans):
        # A damaged file: a resynchronisation can take a byte inside a frame for a start byte
        # and its length past good frames; split again, a byte at a time after a bad CRC.
        stamps, spans, skipped = _checked_frames(buf)
        starts = np.array([s for s, _ in spans], dtype=np.int64)
        good = np.arange(len(spans))
    starts = starts[good]
    v2 = u8[starts] == 0xFD
    msgid = _msgids(u8, starts, v2)
    sysid = _header_field(u8, starts, v2, _SYS_AT).astype(np.int64)
    # Every frame's decoded JSON: numeric messages a message type at a time, the others
    # (strings) one by one.
    decoded_array = np.full(len(starts), None, dtype=object)
    for mid in np.unique(msgid).tolist():
        where = np.flatnonzero(msgid == mid)
        batch = _decode_batch(u8, starts[where], int(mid))
        if batch is not None:
            decoded_array[where] = batch
    decoded: list[bytes | None] = decoded_array.tolist()
    span_list = [spans[i] for i in good.tolist()]
    sides = _tlog_sides(sysid, msgid, lambda i: buf[span_list[i][0]:span_list[i][1]], vehicle)
    record["gcs_systems"] = ",".join(str(k) for k, v in sides.items() if v == "tx")
    record["other_systems"] = ",".join(str(k) for k, v in sides.items() if v.startswith("sys"))
    received = np.ones(256, dtype=bool)  # per system id: raw frames "rx" but a ground station's
    received[[k for k, v in sides.items() if v == "tx"]] = False
    rx = received[sysid]
    raws = _raw_frames_json(buf, u8, starts, span_list, msgid, sysid, rx, v2)
    stamp_ns = np.asarray(stamps, dtype=np.int64)[good] * 1000
    log_ns = np.maximum.accumulate(stamp_ns) if len(stamp_ns) else stamp_ns  # a host clock step back: held
    keep = np.ones(len(starts), dtype=bool)
    for i in [i for i, data in enumerate(decoded) if data is None]:
        try:
            _, _, decoded[i] = schemas.frame_json(buf[span_list[i][0]:span_list[i][1]])
        except codec.FrameDecodeError:
            keep[i] = False
    if not keep.all():
        skipped += int(np.count_nonzero(~keep))
        kept = np.flatnonzero(keep).tolist()
        decoded = [decoded[i] for i in kept]
        raws = [raws[i] for i in kept]
        msgid, sysid, stamp_ns, log_ns = msgid[keep], sysid[keep], stamp_ns[keep], log_ns[keep]
    keys, first, key_of = np.unique(msgid * 256 + sysid, return_index=True, return_inverse=True)
    out = _Out(out_path, "host", record)
    try:
        raw_cid = out.channel(TOPIC_RAW, "ucfas.MavlinkRawFrame", schemas.RAW_FRAME_SCHEMA)
        cid_of_key = np.zeros(len(keys), dtype=np.int64)
        for k in np.argsort(first, kind="stable").tolist():  # channels in order of first appearance
            mid, system = divmod(int(keys[k]), 256)  # once per (message, system): its side's topic
            name = codec.message_spec(mid).name
            side = sides[system]
            topic = other_system_topic(side, name) if side.startswith("sys") else decoded_topic(
                Direction(side), name)
            cid_of_key[k] = out.channel(topic, f"mavlink.{name}", schemas.message_schema(name))
        n = len(msgid)
        channel_ids = np.empty(2 * n, dtype=np.int64)
        channel_ids[0::2] = raw_cid
        channel_ids[1::2] = cid_of_key[key_of.reshape(-1)]
        datas: list[bytes] = [None] * (2 * n)  # type: ignore[list-item]
        datas[0::2] = raws
        datas[1::2] = decoded
        out.sink.add_batch(channel_ids, np.repeat(log_ns, 2), datas, np.repeat(stamp_ns, 2))
    except BaseException:
        out.abort()
        raise
    return out, n, skipped


# --- DataFlash ------------------------------------------------------------------------

_DF_FLOAT = set("fdeEcCL")
_DF_STRING = set("nNZ")
_DF_SKIP = {"FMT", "FMTU", "UNIT", "MULT"}


def _dataflash_schema(name: str, columns: list[str], fmt: str) -> dict[str, Any]:
    properties: dict[str, Any] = {}
    for col, ch in zip(columns, fmt, strict=False):
        if ch in _DF_FLOAT:
            properties[col] = dict(schemas.FLOAT_SCHEMA, description=f"DataFlash type {ch}")
        elif ch in _DF_STRING:
            properties[col] = {"type": "string", "description": f"DataFlash type {ch}"}
        elif ch == "a":
            properties[col] = {"type": "array", "items": {"type": "integer"}, "description": "int16_t[32]"}
        else:
            properties[col] = {"type": "integer", "description": f"DataFlash type {ch}"}
    return {
        "$schema": schemas.JSON_SCHEMA_DIALECT,
        "title": f"ardupilot.{name}",
        "description": f"ArduPilot DataFlash message {name}; TimeUS in us since boot",
        "type": "object",
        "properties": properties,
    }


def _df_value(value: Any) -> Any:
    if isinstance(value, float):
        return schemas.encode_float(value)
    if isinstance(value, bytes):
        return value.decode("ascii", "replace").rstrip("\x00")
    if isinstance(value, (list, tuple, array.array)):
        return [_df_value(v) for v in value]
    return value


def _import_dataflash(source: Path, out_path: Path) -> tuple[_Out, int, int]:
    from pymavlink import DFReader

    try:
        reader = DFReader.DFReader_binary(str(source), zero_time_base=False)
    except (struct.error, ValueError, IndexError, KeyError) as exc:
        raise VehicleLogError(f"{source}: not a readable DataFlash log ({exc})") from None
    out = _Out(out_path, "vehicle", _import_record(source, "dataflash"))
    t_ns = records = 0
    cids: dict[str, int] = {}
    try:
        while True:
            try:
                m = reader.recv_msg()
            except (struct.error, ValueError, IndexError, KeyError):
                break  # a truncated tail: what came before is kept
            if m is None:
                break
            name = m.get_type()
            if name in _DF_SKIP or name == "BAD_DATA":
                continue
            columns = list(m.fmt.columns)
            values = {c: _df_value(getattr(m, c, None)) for c in columns}
            us = values.get("TimeUS")
            if isinstance(us, int):
                t_ns = max(t_ns, us * 1000)
            cid = cids.get(name)
            if cid is None:
                cid = cids[name] = out.channel(
                    f"/ardupilot/{name}", f"ardupilot.{name}", _dataflash_schema(name, columns, m.fmt.format)
                )
            out.sink.add(cid, t_ns, orjson.dumps(values), t_ns)
            records += 1
            if name == "MSG" and isinstance(values.get("Message"), str):
                out.log_line(t_ns, 2, values["Message"], "ardupilot")
    except BaseException:
        out.abort()
        raise
    return out, records, 0


# --- entry point ----------------------------------------------------------------------

_IMPORTERS: dict[str, Callable[[Path, Path], tuple[_Out, int, int]]] = {
    "ulog": _import_ulog,
    "tlog": _import_tlog,
    "dataflash": _import_dataflash,
}


def _import_record(source: Path, fmt: str) -> dict[str, str]:
    versions = collect_versions()
    record = {
        "source": source.name,
        "format": fmt,
        "source_bytes": str(source.stat().st_size),
        "imported_unix_s": f"{time.time():.3f}",
        "ucfas-mav": versions.get("ucfas-mav", ""),
    }
    for package in ("pyulog", "pymavlink"):
        try:
            from importlib import metadata

            record[package] = metadata.version(package)
        except Exception:
            record[package] = ""
    return record


def import_log(
    source: str | Path, output: str | Path, *, fmt: str | None = None, overwrite: bool = False
) -> ImportReport:
    """Import an autopilot log (ULog, tlog or DataFlash) into an MCAP file.

    Args:
        source: the autopilot log.
        output: the MCAP file to write (written to ``<output>.part`` and renamed when done,
            so a failed import leaves nothing half-written).
        fmt: ``"ulog"``, ``"tlog"`` or ``"dataflash"``; None: detected from the file.
        overwrite: replace ``output`` if it exists.

    Raises:
        VehicleLogError: missing, unknown format, unreadable, empty, or ``output`` exists.
    """
    source, output = Path(source), Path(output)
    if not source.is_file():
        raise VehicleLogError(f"{source}: no such file")
    if source.stat().st_size == 0:
        raise VehicleLogError(f"{source}: empty file")
    if output.exists() and not overwrite:
        raise VehicleLogError(f"{output}: exists (use --force to overwrite)")
    if output.resolve() == source.resolve():
        raise VehicleLogError(f"{output}: the output would overwrite the source")
    fmt = fmt or detect_format(source)
    if fmt not in _IMPORTERS:
        raise VehicleLogError(f"unknown format {fmt!r} (one of {', '.join(FORMATS)})")
    part = output.with_name(output.name + ".part")
    t0 = time.perf_counter()
    try:
        out, records, skipped = _IMPORTERS[fmt](source, part)
        counts = out.finish()
        first, last = out.sink.first_ns, out.sink.last_ns
    except BaseException:
        part.unlink(missing_ok=True)
        raise
    elapsed = time.perf_counter() - t0
    total = sum(counts.values())
    if records == 0:
        part.unlink(missing_ok=True)
        raise VehicleLogError(f"{source}: no {fmt} messages could be read")
    os.replace(part, output)
    return ImportReport(
        source=source,
        output=output,
        format=fmt,
        record_count=records,
        message_count=total,
        topic_counts=dict(sorted(counts.items())),
        skipped_count=skipped,
        start_ns=int(first or 0),
        end_ns=int(last),
        clock="host" if fmt == "tlog" else "vehicle",
        elapsed_s=elapsed,
    )
