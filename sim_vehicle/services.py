"""MAVLink services of the bundled vehicle: parameters, commands, TIMESYNC, AUTOPILOT_VERSION.

Parameters (PARAM protocol, all MAV_PARAM_TYPE_REAL32): values are held as the float32
the wire carries, so what a client reads is exactly what the vehicle uses (thrust =
throttle * UCF_THR_MAX with the float32 UCF_THR_MAX). PARAM_SET of a read-only parameter,
of an unknown type, or of a non-finite or out-of-range value is refused by echoing the
unchanged value (counted); PARAM_SET / PARAM_REQUEST_READ of an unknown name is answered by
a STATUSTEXT warning and no PARAM_VALUE (as ArduPilot; the client times out).

Commands (COMMAND_LONG and COMMAND_INT) are routed by :class:`CommandRouter` to handlers
that return a MAV_RESULT; every command addressed to this vehicle gets one COMMAND_ACK, an
unknown one MAV_RESULT_UNSUPPORTED.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass

from sim_vehicle import __version__
from sim_vehicle.mavlink_io import mavlink2

M = mavlink2

#: AUTOPILOT_VERSION ids of the bundled vehicle ("UC", "FS"); real PX4/ArduPilot differ.
VENDOR_ID = 0x5543
PRODUCT_ID = 0x4653
#: Former MAV_PROTOCOL_CAPABILITY_SET_ACTUATOR_TARGET (bit 10, now RESERVED3 in common.xml).
CAPABILITY_SET_ACTUATOR_TARGET = 1024
CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | CAPABILITY_SET_ACTUATOR_TARGET
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
)


def f32(value: float) -> float:
    """``value`` rounded to IEEE float32 (what a REAL32 parameter carries)."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


def _id_bytes(name: str) -> bytes:
    return name.encode("ascii")[:16]


@dataclass(slots=True)
class ParamDef:
    """One vehicle parameter.

    Attributes:
        name: MAVLink param_id (<= 16 characters).
        value: current value (float32-exact).
        read_only: PARAM_SET refused (echo unchanged).
        minimum, maximum: accepted range for PARAM_SET.
        on_set: called with the new value after an accepted PARAM_SET.
    """

    name: str
    value: float
    read_only: bool = False
    minimum: float = -math.inf
    maximum: float = math.inf
    on_set: Callable[[float], None] | None = None


@dataclass(frozen=True, slots=True)
class ParamResult:
    """Outcome of a PARAM_SET: accepted or not, and why."""

    accepted: bool
    reason: str = ""


class ParamStore:
    """The vehicle's parameters in a fixed order (their PARAM_VALUE index)."""

    def __init__(self, defs: list[ParamDef]) -> None:
        self._defs: dict[str, ParamDef] = {}
        for d in defs:
            if len(d.name) > 16 or d.name in self._defs:
                raise ValueError(f"bad or duplicate parameter name {d.name!r}")
            d.value = f32(d.value)
            self._defs[d.name] = d
        self._names = list(self._defs)

    def __len__(self) -> int:
        return len(self._names)

    def __contains__(self, name: str) -> bool:
        return name in self._defs

    def names(self) -> list[str]:
        return list(self._names)

    def get(self, name: str) -> float:
        return self._defs[name].value

    def index(self, name: str) -> int:
        return self._names.index(name)

    def name_at(self, index: int) -> str | None:
        return self._names[index] if 0 <= index < len(self._names) else None

    def set_internal(self, name: str, value: float) -> None:
        """Set a value from inside the vehicle (no checks, no callback)."""
        self._defs[name].value = f32(value)

    def set(self, name: str, value: float, param_type: int = M.MAV_PARAM_TYPE_REAL32) -> ParamResult:
        """PARAM_SET semantics: checks, then store and call ``on_set``."""
        d = self._defs[name]
        if d.read_only:
            return ParamResult(False, f"{name} is read-only")
        if param_type != M.MAV_PARAM_TYPE_REAL32:
            return ParamResult(False, f"{name} is REAL32 (got param_type {param_type})")
        if not math.isfinite(value):
            return ParamResult(False, f"{name}: value must be finite")
        if not d.minimum <= value <= d.maximum:
            return ParamResult(False, f"{name}: {value:g} outside [{d.minimum:g}, {d.maximum:g}]")
        d.value = f32(value)
        if d.on_set is not None:
            d.on_set(d.value)
        return ParamResult(True)

    def value_message(self, name: str) -> M.MAVLink_param_value_message:
        """PARAM_VALUE for ``name``."""
        return M.MAVLink_param_value_message(
            _id_bytes(name),
            self._defs[name].value,
            M.MAV_PARAM_TYPE_REAL32,
            len(self._names),
            self._names.index(name),
        )


@dataclass(frozen=True, slots=True)
class CommandArgs:
    """A COMMAND_LONG or COMMAND_INT, normalized.

    Attributes:
        command: MAV_CMD id.
        params: param1..param7 as floats (COMMAND_INT: x, y as int, z float).
        source_system, source_component: the sender (the ACK is addressed to it).
        is_int: arrived as COMMAND_INT.
        frame: COMMAND_INT frame (0 for COMMAND_LONG).
    """

    command: int
    params: tuple[float, float, float, float, float, float, float]
    source_system: int
    source_component: int
    is_int: bool = False
    frame: int = 0

    @staticmethod
    def from_message(msg: object) -> CommandArgs:
        hdr = msg.get_header()  # type: ignore[attr-defined]
        if msg.get_msgId() == M.MAVLINK_MSG_ID_COMMAND_INT:  # type: ignore[attr-defined]
            p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)  # type: ignore[attr-defined]
            return CommandArgs(
                msg.command,
                tuple(float(v) for v in p),
                hdr.srcSystem,
                hdr.srcComponent,  # type: ignore[attr-defined]
                True,
                msg.frame,
            )  # type: ignore[attr-defined]
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)  # type: ignore[attr-defined]
        return CommandArgs(msg.command, tuple(float(v) for v in p), hdr.srcSystem, hdr.srcComponent)  # type: ignore[attr-defined]


@dataclass(frozen=True, slots=True)
class CommandResult:
    """A handler's answer: MAV_RESULT, optional STATUSTEXT reason, messages to send after the ACK."""

    result: int
    reason: str = ""
    followups: tuple[object, ...] = ()


CommandHandler = Callable[[CommandArgs], CommandResult]


class CommandRouter:
    """Map MAV_CMD ids to handlers; unknown ids answer MAV_RESULT_UNSUPPORTED."""

    def __init__(self) -> None:
        self._handlers: dict[int, CommandHandler] = {}

    def register(self, command: int, handler: CommandHandler) -> None:
        self._handlers[command] = handler

    def handle(self, args: CommandArgs) -> CommandResult:
        h = self._handlers.get(args.command)
        if h is None:
            return CommandResult(M.MAV_RESULT_UNSUPPORTED, f"command {args.command} unsupported")
        return h(args)

    @staticmethod
    def ack(args: CommandArgs, result: int) -> M.MAVLink_command_ack_message:
        return M.MAVLink_command_ack_message(
            args.command, result, 0, 0, args.source_system, args.source_component
        )


def timesync_reply(msg: object, now_ns: int) -> M.MAVLink_timesync_message | None:
    """Answer a TIMESYNC request (tc1 == 0) with the vehicle's clock [ns]; ignore answers.

    The answer's tc1 is at least 1: tc1 == 0 would read as a request (at boot, time is 0).
    """
    if msg.tc1 != 0:  # type: ignore[attr-defined]
        return None
    return M.MAVLink_timesync_message(max(1, now_ns), msg.ts1)  # type: ignore[attr-defined]


def _version_word(version: str) -> int:
    parts = [int(p) if p.isdigit() else 0 for p in version.split(".")[:3]]
    parts += [0] * (3 - len(parts))
    return (parts[0] << 24) | (parts[1] << 16) | (parts[2] << 8) | 0xFF  # FIRMWARE_VERSION_TYPE_OFFICIAL


def autopilot_version() -> M.MAVLink_autopilot_version_message:
    """AUTOPILOT_VERSION identifying the bundled vehicle (vendor 0x5543, product 0x4653)."""
    word = _version_word(__version__)
    return M.MAVLink_autopilot_version_message(
        CAPABILITIES,
        word,
        0,
        0,
        0,
        list(b"ucfassim"),
        [0] * 8,
        [0] * 8,
        VENDOR_ID,
        PRODUCT_ID,
        (VENDOR_ID << 48) | (PRODUCT_ID << 32) | 1,
        [0] * 18,
    )


def statustext(severity: int, text: str) -> M.MAVLink_statustext_message:
    """STATUSTEXT with ``text`` cut to the 50 characters one message carries."""
    return M.MAVLink_statustext_message(severity, text.encode("ascii", "replace")[:50], 0, 0)
