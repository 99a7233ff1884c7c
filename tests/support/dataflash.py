"""A small ArduPilot DataFlash (.bin) writer for tests, by the format's definition: every
message is ``0xA3 0x95 <type>`` and its fields packed little-endian; ``FMT`` (type 128,
89 bytes: ``BBnNZ`` ``Type,Length,Name,Format,Columns``) describes each type before its
first message, ``UNIT`` (``QbZ`` ``TimeUS,Id,Label``) names the unit letters and ``FMTU``
(``QBNN`` ``TimeUS,FmtType,UnitIds,MultIds``) gives each type's units
(``libraries/AP_Logger/LogStructure.h``). The message layouts of ArduCopter used by the
tests are :data:`RATE` and :data:`CTUN` (``libraries/AC_AttitudeControl/LogStructure.h``,
``ArduCopter/Log.cpp``; CTUN as ArduCopter 4.5 logs it, see the real log in
``tests/data/vehicle_logs``)."""

from __future__ import annotations

import struct
from pathlib import Path

_HEAD = b"\xa3\x95"
_STRUCT = {"B": "B", "b": "b", "h": "h", "H": "H", "i": "i", "I": "I", "f": "f", "d": "d", "Q": "Q",
           "q": "q", "e": "i", "n": "4s", "N": "16s", "Z": "64s"}

#: (name, format, columns, unit ids)
RATE = ("RATE", "Qfffffffffffff", "TimeUS,RDes,R,ROut,PDes,P,POut,YDes,Y,YOut,ADes,A,AOut,AOutSlew",
        "skk-kk-kk-oo--")
CTUN = ("CTUN", "Qffffffefffhh", "TimeUS,ThI,ABst,ThO,ThH,DAlt,Alt,BAlt,DSAlt,SAlt,TAlt,DCRt,CRt",
        "s----mmmmmmnn")
_FMT = ("FMT", "BBnNZ", "Type,Length,Name,Format,Columns")
_UNIT = ("UNIT", "QbZ", "TimeUS,Id,Label")
_FMTU = ("FMTU", "QBNN", "TimeUS,FmtType,UnitIds,MultIds")
#: ArduPilot's unit letters used above (``log_Units``).
_UNITS = {"s": "s", "k": "deg/s", "E": "rad/s", "m": "m", "n": "m/s", "o": "m/s/s", "-": ""}


def _pack(fmt: str) -> struct.Struct:
    return struct.Struct("<" + "".join(_STRUCT[c] for c in fmt))


class DataFlashWriter:
    """Writes a DataFlash log: :meth:`define` a message type, then :meth:`write` its messages."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self._types: dict[str, tuple[int, struct.Struct, int]] = {}
        self._fmt = _pack(_FMT[1])
        self._emit_fmt(128, *_FMT)
        self._define_plain(*_UNIT, type_id=177)
        self._define_plain(*_FMTU, type_id=178)
        for letter, label in _UNITS.items():
            self.write("UNIT", 0, ord(letter), label.encode())

    def _emit_fmt(self, type_id: int, name: str, fmt: str, columns: str) -> None:
        length = 3 + _pack(fmt).size
        self._buf += _HEAD + bytes([128]) + self._fmt.pack(
            type_id, length, name.encode(), fmt.encode(), columns.encode())

    def _define_plain(self, name: str, fmt: str, columns: str, *, type_id: int) -> None:
        self._emit_fmt(type_id, name, fmt, columns)
        self._types[name] = (type_id, _pack(fmt), len(columns.split(",")))

    def define(self, layout: tuple[str, str, str, str], type_id: int) -> None:
        """Describe a message type (``FMT``) and its units (``FMTU``)."""
        name, fmt, columns, units = layout
        self._define_plain(name, fmt, columns, type_id=type_id)
        self.write("FMTU", 0, type_id, units.encode(), ("F" + "-" * (len(units) - 1)).encode())

    def write(self, name: str, *values: object) -> None:
        """One message of a defined type, its fields in column order."""
        type_id, packer, n = self._types[name]
        assert len(values) == n, (name, len(values), n)
        self._buf += _HEAD + bytes([type_id]) + packer.pack(*values)

    def save(self, path: Path) -> Path:
        path.write_bytes(bytes(self._buf))
        return path
