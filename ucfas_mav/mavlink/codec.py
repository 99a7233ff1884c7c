"""The project's one MAVLink codec: frames to records and messages to frames, byte-exact.

Used by the bridge's link (:mod:`ucfas_mav.mavlink.link`), the bundled vehicle
(:mod:`sim_vehicle.mavlink_io`) and the recorder (:mod:`ucfas_mav.log.schemas`).

* :func:`message_spec`: one definition per message of pymavlink's dialect (the one
  ``mavutil`` uses, ``MAVLINK20=1``), taken from the generated class's public
  definition (``fieldnames``, ``fieldtypes``, ``orders``, ``lengths``, ``crc_extra``,
  ``unpacker``): wire layout, CRC_EXTRA, units, enums.
* :func:`decode`: one whole frame -> a :class:`Message` record: a small immutable record
  of the codec's own (one type per message, a ``tuple`` subclass), with the message's
  fields as attributes (``m.roll``, ``m.param_id``) and the frame's facts beside them:
  ``rx_ns`` (host receive time [ns since epoch], explicit, set by whoever read the
  bytes), ``sysid``, ``compid``, ``frame_seq``, ``signed``, ``raw`` (the frame, byte-exact)
  and ``src_addr`` (the datagram's sender, or None). Field values are those pymavlink's
  ``MAVLink.decode`` gives (``char[N]`` as ``str`` cut at the first NUL, other arrays as
  tuples), checked for every message of the dialect by the tests.
* :func:`pack`: the unsigned MAVLink 2 frame of a pymavlink message object (built with
  its public constructor or ``*_encode``), the bytes ``msg.pack(mav)`` gives.
* :func:`crc16`: CRC-16/MCRF4XX (X.25), the C version pymavlink uses when installed.
* :func:`split`: the whole unsigned MAVLink 2 frames of a datagram.
* :func:`reset_parser`: drop a partial frame from a pymavlink parser (a datagram is a unit).

Signed frames are verified by pymavlink's parser with the project's safe check
(:mod:`ucfas_mav.mavlink.signing`); their bytes then decode here like any other.
Frame layout: MAVLink 2 ``0xFD len incompat compat seq sysid compid msgid[3] payload
crc[2] (signature[13])``, MAVLink 1 ``0xFE len seq sysid compid msgid payload crc[2]``
(mavlink/mavlink ``doc/MAVLink2.md``; pymavlink ``generator/mavgen_python.py``).
"""

from __future__ import annotations

import os
import struct
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil
from pymavlink.generator import mavcrc

from ucfas_mav.core.errors import UcfasError
from ucfas_mav.mavlink._pymavlink import char_field_bytes, reset_parser

#: The dialect module (pymavlink's ``mavutil.mavlink``).
mavlink = mavutil.mavlink

_V1 = 0xFE
_V2 = 0xFD
_SIGNED = 0x01
_HDR2 = struct.Struct("<BBBBBBBHB")
_U16 = struct.Struct("<H")
_MCRF4XX = mavcrc.mcrf4xx

#: The facts of a frame every record carries after the message's fields (none of them is a
#: field name in the dialect: checked when a record type is built).
FRAME_ATTRIBUTES = ("rx_ns", "sysid", "compid", "frame_seq", "signed", "raw", "src_addr")


class FrameDecodeError(UcfasError, ValueError):
    """A byte string that is not one whole MAVLink frame of a known message."""


def crc16(buf: bytes | bytearray) -> int:
    """MAVLink's CRC-16/MCRF4XX (X.25) of ``buf``, seed 0xFFFF."""
    if _MCRF4XX is not None:
        return _MCRF4XX(buf, 0xFFFF)
    return mavcrc.x25crc(buf).crc


# --- message definitions ------------------------------------------------------------

_FLOAT_TYPES = ("float", "double")
#: (lowest, highest) value of each MAVLink integer base type.
INT_RANGES: dict[str, tuple[int, int]] = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}


@dataclass(frozen=True, slots=True)
class FieldSpec:
    """One field of a MAVLink message.

    Attributes:
        name: field name.
        mavtype: MAVLink base type (``uint8_t``, ``float``, ``char``, ...).
        array_length: 0 for a scalar, else the array length.
        unit: MAVLink unit string (``""`` when none).
        enum: enum name the field takes values from (``""`` when none).
        display: ``"bitmask"`` when the field is a bitmask of ``enum``.
    """

    name: str
    mavtype: str
    array_length: int
    unit: str
    enum: str
    display: str

    @property
    def is_float(self) -> bool:
        return self.mavtype in _FLOAT_TYPES

    @property
    def is_string(self) -> bool:
        return self.mavtype == "char"


@dataclass(frozen=True, slots=True)
class MessageSpec:
    """A MAVLink message definition with its wire layout.

    Attributes:
        msgid, name, crc_extra: the message's id, name and CRC_EXTRA byte.
        fields: the fields in definition order (the record's attribute order).
        unpacker: ``struct`` of the whole payload in wire order (untruncated).
        layout: per field of ``fields``: (index into the unpacked tuple, element count,
            kind), kind 0 scalar number, 1 string, 2 array.
        has_float, has_string: any float field, any ``char[N]`` field.
        record: the :class:`Message` subclass of this message.
    """

    msgid: int
    name: str
    crc_extra: int
    fields: tuple[FieldSpec, ...]
    unpacker: struct.Struct
    layout: tuple[tuple[int, int, int], ...]
    has_float: bool
    has_string: bool
    record: type[Message]
    #: (unpacked tuple, rx_ns, sysid, compid, seq, signed, raw, src_addr) -> record
    build: Callable[..., Message]


class Message(tuple):
    """A decoded MAVLink message (base of the per-message record types; see the module doc).

    Class attributes of each record type: ``msgid``, ``msgname``, ``fieldnames``.
    """

    __slots__ = ()
    msgid: int = -1
    msgname: str = ""
    fieldnames: tuple[str, ...] = ()

    def fields(self) -> dict[str, Any]:
        """The message's fields by name (no frame attributes)."""
        return dict(zip(self.fieldnames, self))

    def __repr__(self) -> str:
        body = ", ".join(f"{k}={v!r}" for k, v in zip(self.fieldnames, self))
        return f"{self.msgname}({body}; sysid={self.sysid}, compid={self.compid})"  # type: ignore[attr-defined]

    def __reduce__(self) -> Any:
        return (_rebuild, (self.msgid, tuple(self)))


def _rebuild(msgid: int, values: tuple[Any, ...]) -> Message:
    spec = message_spec(msgid)
    assert spec is not None
    return tuple.__new__(spec.record, values)


def _record_type(name: str, msgid: int, fieldnames: tuple[str, ...]) -> type[Message]:
    from operator import itemgetter

    clash = set(fieldnames) & set(FRAME_ATTRIBUTES)
    if clash:  # a dialect change; refuse rather than shadow a field
        raise FrameDecodeError(f"MAVLink message {name} has fields named like frame attributes: {clash}")
    ns: dict[str, Any] = {"__slots__": (), "msgid": msgid, "msgname": name, "fieldnames": fieldnames}
    for i, attr in enumerate((*fieldnames, *FRAME_ATTRIBUTES)):
        ns[attr] = property(itemgetter(i), doc=f"{attr} (item {i})")
    return type(name, (Message,), ns)


def _ascii(value: bytes) -> str:
    return value.split(b"\x00", 1)[0].decode("ascii", errors="replace")


def _compile_record_builder(
    record: type[Message], layout: list[tuple[int, int, int]]
) -> Callable[..., Message]:
    """One compiled constructor per message type: the link and the vehicle decode every
    frame, and a per-field loop costs several times more."""
    items = []
    for start, count, kind in layout:
        if kind == 0:
            items.append(f"t[{start}]")
        elif kind == 1:
            items.append(f"_ascii(t[{start}])")
        else:
            items.append(f"t[{start}:{start + count}]")
    items += list(FRAME_ATTRIBUTES)
    args = ", ".join(FRAME_ATTRIBUTES)
    source = f"lambda t, {args}: _new(_cls, ({', '.join(items)},))"
    return eval(source, {"_ascii": _ascii, "_new": tuple.__new__, "_cls": record})  # names from the dialect


#: Definitions built so far, known ids only: a cache keyed by every id asked for would grow
#: with each unknown id a hostile sender makes up (24 bits of them).
_SPECS: dict[int, MessageSpec] = {}


def message_spec(msgid: int) -> MessageSpec | None:
    """The definition of message ``msgid`` in pymavlink's dialect, or None if unknown."""
    spec = _SPECS.get(msgid)
    if spec is not None:
        return spec
    cls = mavlink.mavlink_map.get(msgid)
    if cls is None:
        return None
    spec = _SPECS[msgid] = _build_spec(msgid, cls)
    return spec


def _build_spec(msgid: int, cls: Any) -> MessageSpec:
    array_by_name = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    units = getattr(cls, "fieldunits_by_name", {}) or {}
    enums = getattr(cls, "fieldenums_by_name", {}) or {}
    displays = getattr(cls, "fielddisplays_by_name", {}) or {}
    fields = tuple(
        FieldSpec(
            name=name,
            mavtype=mavtype,
            array_length=int(array_by_name.get(name, 0)),
            unit=units.get(name, ""),
            enum=enums.get(name, ""),
            display=displays.get(name, ""),
        )
        for name, mavtype in zip(cls.fieldnames, cls.fieldtypes)
    )
    # The unpacker yields elements in wire order (ordered_fieldnames); cls.orders maps the
    # i-th field of ``fieldnames`` to its wire position, cls.lengths gives element counts.
    lengths = list(cls.lengths)
    layout = []
    for i, spec in enumerate(fields):
        order = cls.orders[i]
        start = sum(lengths[:order])
        kind = 1 if spec.is_string else 2 if spec.array_length > 0 else 0
        layout.append((start, lengths[order], kind))
    record = _record_type(cls.msgname, msgid, tuple(f.name for f in fields))
    return MessageSpec(
        msgid=msgid,
        name=cls.msgname,
        crc_extra=cls.crc_extra,
        fields=fields,
        unpacker=cls.unpacker,
        layout=tuple(layout),
        has_float=any(f.is_float for f in fields),
        has_string=any(f.is_string for f in fields),
        record=record,
        build=_compile_record_builder(record, layout),
    )


@cache
def _name_to_msgid() -> dict[str, int]:
    return {cls.msgname: msgid for msgid, cls in mavlink.mavlink_map.items()}


def message_spec_by_name(name: str) -> MessageSpec | None:
    """The definition of message ``name`` (e.g. ``"ATTITUDE"``), or None if unknown."""
    msgid = _name_to_msgid().get(name)
    return None if msgid is None else message_spec(msgid)


def message_names() -> list[str]:
    """Names of every message of the dialect, sorted."""
    return sorted(_name_to_msgid())


# --- headers ------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class FrameHeader:
    """Header of one MAVLink frame.

    Attributes:
        version: 1 or 2.
        msgid, sysid, compid, seq: header fields.
        payload_len: payload length on the wire [bytes] (MAVLink 2 may truncate zeros).
        signed: MAVLink 2 signature present.
        crc: CRC on the wire.
    """

    version: int
    msgid: int
    sysid: int
    compid: int
    seq: int
    payload_len: int
    signed: bool
    crc: int


#: :class:`FrameHeader`'s fields in order.
HeaderValues = tuple[int, int, int, int, int, int, bool, int]


def header_values(raw: bytes) -> HeaderValues:
    """:class:`FrameHeader`'s fields of one whole frame as a tuple (no object built).

    Raises:
        FrameDecodeError: too short, a bad start byte, or a length the header contradicts.
    """
    n = len(raw)
    if n < 8:
        raise FrameDecodeError(f"frame too short ({n} bytes)")
    magic = raw[0]
    if magic == _V2:
        if n < 12:
            raise FrameDecodeError(f"MAVLink 2 frame too short ({n} bytes)")
        mlen = raw[1]
        signed = bool(raw[2] & _SIGNED)
        expected = 12 + mlen + (13 if signed else 0)
        if n != expected:
            raise FrameDecodeError(f"frame length {n} does not match its header ({expected})")
        return (
            2, raw[7] | (raw[8] << 8) | (raw[9] << 16), raw[5], raw[6], raw[4], mlen, signed,
            raw[10 + mlen] | (raw[11 + mlen] << 8),
        )  # fmt: skip
    if magic == _V1:
        mlen = raw[1]
        if n != 8 + mlen:
            raise FrameDecodeError(f"frame length {n} does not match its header ({8 + mlen})")
        return 1, raw[5], raw[3], raw[4], raw[2], mlen, False, raw[6 + mlen] | (raw[7 + mlen] << 8)
    raise FrameDecodeError(f"bad MAVLink start byte 0x{magic:02x}")


def header_ids(data: bytes) -> tuple[int, int, int, int]:
    """(msgid, sysid, compid, seq) from whatever header ``data`` starts with, (0, 0, 0, 0)
    if none: lenient, for bytes a parser rejected (the offsets are :func:`header_values`')."""
    n = len(data)
    if n >= 10 and data[0] == _V2:
        return data[7] | (data[8] << 8) | (data[9] << 16), data[5], data[6], data[4]
    if n >= 6 and data[0] == _V1:
        return data[5], data[3], data[4], data[2]
    return 0, 0, 0, 0


def parse_header(raw: bytes) -> FrameHeader:
    """Header of one whole frame; :class:`FrameDecodeError` if the length does not match."""
    return FrameHeader(*header_values(raw))


def frame_crc_ok(raw: bytes) -> bool:
    """True when the frame's CRC (with the message's CRC_EXTRA) is right; False if unknown."""
    try:
        header = header_values(raw)
    except FrameDecodeError:
        return False
    spec = message_spec(header[1])
    if spec is None:
        return False
    end = (10 if header[0] == 2 else 6) + header[5]
    return crc16(raw[1:end] + bytes((spec.crc_extra,))) == header[7]


def unpack_frame(raw: bytes) -> tuple[HeaderValues, MessageSpec, tuple[Any, ...]]:
    """(header values, spec, payload unpacked in wire order) of one whole frame (no CRC check).

    Raises:
        FrameDecodeError: not one whole frame, or a message id unknown to the dialect.
    """
    header = header_values(raw)
    version, msgid, mlen = header[0], header[1], header[5]
    spec = message_spec(msgid)
    if spec is None:
        raise FrameDecodeError(f"unknown MAVLink message id {msgid}")
    start = 10 if version == 2 else 6
    payload = raw[start : start + mlen]
    size = spec.unpacker.size
    if mlen != size:  # MAVLink 2 trims trailing zeros (a longer payload: extensions we lack)
        payload = payload[:size] if mlen > size else payload + bytes(size - mlen)
    return header, spec, spec.unpacker.unpack(payload)


# --- records ------------------------------------------------------------------------


def decode(
    raw: bytes, rx_ns: int = 0, *, signed: bool = False, src_addr: Any = None, check_crc: bool = True
) -> Message | None:
    """The record of one whole frame, or None (bad CRC, unknown message, not one frame).

    Args:
        raw: one whole MAVLink 1 or 2 frame, byte-exact (signature block included).
        rx_ns: host receive time [ns since epoch] (0 when not received: a log, a test).
        signed: the frame's signature was verified (by the caller's signing check).
        src_addr: the datagram's sender, carried to the record.
        check_crc: check the CRC (off for bytes a parser already checked).
    """
    try:
        header, spec, t = unpack_frame(raw)
    except FrameDecodeError:
        return None
    if check_crc:
        end = (10 if header[0] == 2 else 6) + header[5]
        if crc16(raw[1:end] + bytes((spec.crc_extra,))) != header[7]:
            return None
    return spec.build(t, rx_ns, header[2], header[3], header[4], signed, bytes(raw), src_addr)


def split(data: bytes) -> list[tuple[int, int, int]] | None:
    """(start, end, msgid) of every whole frame of a datagram that is a clean sequence of
    unsigned MAVLink 2 frames; None otherwise (then a full parser must judge it)."""
    out = []
    i, n = 0, len(data)
    while i < n:
        if data[i] != _V2 or n - i < 12 or data[i + 2] != 0:
            return None
        end = i + 12 + data[i + 1]
        if end > n:
            return None
        out.append((i, end, data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)))
        i = end
    return out


def decode_datagram(data: bytes, rx_ns: int, src_addr: Any = None) -> list[Message | None] | None:
    """The records of a datagram of whole unsigned MAVLink 2 frames (None for a frame with a
    bad CRC or an unknown id), or None when the datagram is not such a sequence."""
    frames = split(data)
    if frames is None:
        return None
    if len(frames) == 1:
        return [decode(data, rx_ns, src_addr=src_addr)]
    return [decode(data[a:b], rx_ns, src_addr=src_addr) for a, b, _ in frames]


# --- packing ------------------------------------------------------------------------


class _PackPlan:
    """Per pymavlink message class: its fields in wire order, flattened for ``struct``."""

    __slots__ = ("crc_extra", "fields", "getter", "msg_id", "unpacker")

    def __init__(self, cls: type) -> None:
        from operator import attrgetter

        self.msg_id = cls.id
        self.crc_extra = bytes((cls.crc_extra,))
        self.unpacker = cls.unpacker
        fmt = bytes(cls.native_format)[1:].decode()
        # (attribute, kind) per wire-ordered field; kind 0 scalar, 1 array, 2 char array:
        # its bytes as given to the constructor, which its own ``pack`` sends (the str
        # attribute is cut at the first NUL; see _pymavlink.char_field_bytes).
        self.fields: list[tuple[str, int]] = []
        for name, ch, alen in zip(cls.ordered_fieldnames, fmt, cls.array_lengths):
            self.fields.append((name, 2) if ch == "c" else (name, 0) if alen == 0 else (name, 1))
        names = [name for name, _ in self.fields]
        scalar = all(kind == 0 for _, kind in self.fields)
        self.getter = attrgetter(*names) if scalar and len(names) > 1 else None

    def payload(self, msg: Any) -> bytes:
        if self.getter is not None:
            return self.unpacker.pack(*self.getter(msg))
        vals: list[Any] = []
        for name, kind in self.fields:
            if kind == 2:
                vals.append(char_field_bytes(msg, name))
            elif kind == 1:
                vals.extend(getattr(msg, name))
            else:
                vals.append(getattr(msg, name))
        return self.unpacker.pack(*vals)


_PLANS: dict[type, _PackPlan] = {}


def pack(msg: Any, seq: int, system_id: int, component_id: int) -> bytes:
    """The unsigned MAVLink 2 frame of pymavlink message ``msg``: ``msg.pack(mav)``'s bytes.

    Same payload truncation (trailing zeros, at least one byte), header and CRC, without
    pymavlink's header object, bytearray copies and CRC object (about 4x cheaper).

    Raises:
        struct.error, OverflowError, TypeError, ValueError: a value outside its field's type.
    """
    cls = type(msg)
    plan = _PLANS.get(cls)
    if plan is None:
        plan = _PLANS[cls] = _PackPlan(cls)
    payload = plan.payload(msg)
    body = payload.rstrip(b"\x00") or payload[:1]
    mid = plan.msg_id
    frame = _HDR2.pack(_V2, len(body), 0, 0, seq, system_id, component_id, mid & 0xFFFF, mid >> 16) + body
    return frame + _U16.pack(crc16(frame[1:] + plan.crc_extra))


__all__ = [
    "FRAME_ATTRIBUTES",
    "INT_RANGES",
    "FieldSpec",
    "FrameDecodeError",
    "FrameHeader",
    "HeaderValues",
    "Message",
    "MessageSpec",
    "crc16",
    "decode",
    "decode_datagram",
    "frame_crc_ok",
    "header_ids",
    "header_values",
    "mavlink",
    "message_names",
    "message_spec",
    "message_spec_by_name",
    "pack",
    "parse_header",
    "reset_parser",
    "split",
    "unpack_frame",
]
