"""JSON schemas and JSON encodings of everything the recorder writes to MCAP.

* MAVLink messages: :func:`message_schema` builds a ``jsonschema`` (draft 2020-12) for any
  message of the dialect from the codec's definition
  (:func:`ucfas_mav.mavlink.codec.message_spec`: types, array lengths, units, enums).
  :func:`decode_frame` turns one raw frame (MAVLink 1 or 2, signed or not) into its
  header and a JSON-ready field dict, with the same values pymavlink's own
  ``MAVLink.decode`` gives (verified for every message type by the tests);
  :func:`ucfas_mav.mavlink.codec.frame_crc_ok` checks the CRC.
* JSON conventions (all topics): ``char[N]`` arrays are strings (cut at the first NUL,
  ASCII with replacement, exactly as pymavlink); ``uint8_t[N]`` and every other array are
  arrays of numbers; 64-bit integers are exact JSON integers; floats are written with
  ``repr`` (exact round trip). JSON has no NaN or infinity, so a non-finite float is
  written as one of the strings ``"NaN"``, ``"Infinity"``, ``"-Infinity"``
  (:func:`encode_float` / :func:`decode_float`); float fields' schemas therefore allow
  ``number`` or one of these strings.
* Foxglove well-known schemas, by exact name: ``foxglove.FrameTransform``,
  ``foxglove.PoseInFrame``, ``foxglove.PosesInFrame``, ``foxglove.Log``.
* The ``/ucfas/step`` schema (:data:`STEP_SCHEMA`) and the raw-frame schema
  (:data:`RAW_FRAME_SCHEMA`).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from functools import cache
from typing import Any

os.environ.setdefault("MAVLINK20", "1")

import orjson

from ucfas_mav.mavlink.codec import (
    INT_RANGES,
    FieldSpec,
    FrameDecodeError,
    FrameHeader,
    HeaderValues,
    message_spec,
    message_spec_by_name,
    unpack_frame,
)

#: Strings standing for non-finite floats in JSON.
NAN_STR = "NaN"
INF_STR = "Infinity"
NEG_INF_STR = "-Infinity"
_NONFINITE_STRINGS = {NAN_STR: math.nan, INF_STR: math.inf, NEG_INF_STR: -math.inf}

JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"


# --- non-finite floats --------------------------------------------------------------


def encode_float(value: float) -> float | str:
    """A float for JSON: itself when finite, else ``"NaN"``, ``"Infinity"`` or ``"-Infinity"``."""
    if math.isfinite(value):
        return value
    if math.isnan(value):
        return NAN_STR
    return INF_STR if value > 0 else NEG_INF_STR


def decode_float(value: float | int | str) -> float:
    """Inverse of :func:`encode_float` (ints are widened to float)."""
    if isinstance(value, str):
        try:
            return _NONFINITE_STRINGS[value]
        except KeyError:
            raise ValueError(f"not a number: {value!r}") from None
    return float(value)


def json_safe(value: Any) -> Any:
    """A deep copy of ``value`` (dicts, lists, tuples, scalars) with non-finite floats encoded."""
    if isinstance(value, float):
        return encode_float(value)
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def _dumps_stdlib(value: Any) -> bytes:
    try:
        return json.dumps(value, separators=(",", ":"), allow_nan=False).encode()
    except ValueError:  # a NaN or infinity somewhere: encode and retry (rare path)
        return json.dumps(json_safe(value), separators=(",", ":"), allow_nan=False).encode()


def dumps(value: Any) -> bytes:
    """Compact UTF-8 JSON bytes of a dict/list tree; non-finite floats encoded (module doc).

    Encoded by ``orjson`` (floats in shortest round-trip form, as ``repr`` gives, about 25x
    faster than the standard library here: float formatting is most of the recorder's
    work); trees ``orjson`` refuses (non-string keys, numpy scalars, integers beyond 64
    bits) go through the standard library, with the same meaning.
    """
    try:
        data = orjson.dumps(value)
    except TypeError:  # orjson.JSONEncodeError is a TypeError
        return _dumps_stdlib(value)
    if b"null" in data:  # orjson writes NaN and infinities as null: encode them, if any
        return orjson.dumps(json_safe(value))
    return data


def dumps_finite(value: Any) -> bytes:
    """:func:`dumps` of a tree the caller knows holds no NaN or infinity (skips the check)."""
    try:
        return orjson.dumps(value)
    except TypeError:
        return _dumps_stdlib(value)


#: Schema fragment of a float that may be non-finite.
FLOAT_SCHEMA: dict[str, Any] = {
    "anyOf": [{"type": "number"}, {"enum": [NAN_STR, INF_STR, NEG_INF_STR]}],
}


# --- MAVLink message definitions (the codec's) -----------------------------------------


@cache
def _json_builder(msgid: int) -> Any:
    """(unpacked tuple, sysid, compid, seq) -> the fields dict of :class:`DecodedFrame`, one
    compiled dict display per message type: the recorder decodes every frame, and a
    per-field loop costs it several times more."""
    spec = message_spec(msgid)
    assert spec is not None
    items = []
    for field, (start, count, kind) in zip(spec.fields, spec.layout):
        if kind == 0:
            value = f"t[{start}]"
        elif kind == 1:
            value = f"_ascii(t[{start}])"
        else:
            value = f"list(t[{start}:{start + count}])"
        items.append(f"{field.name!r}: {value}")
    items += ["'_sysid': sysid", "'_compid': compid", "'_seq': seq"]
    source = "lambda t, sysid, compid, seq: {" + ", ".join(items) + "}"
    return eval(source, {"_ascii": _ascii, "list": list})  # names from the dialect's XML


def _ascii(value: bytes) -> str:
    return value.split(b"\x00", 1)[0].decode("ascii", errors="replace")


def _field_schema(spec: FieldSpec) -> dict[str, Any]:
    if spec.is_string:
        out: dict[str, Any] = {"type": "string", "maxLength": spec.array_length or 1}
    else:
        if spec.is_float:
            element: dict[str, Any] = dict(FLOAT_SCHEMA)
        else:
            lo, hi = INT_RANGES[spec.mavtype]
            element = {"type": "integer", "minimum": lo, "maximum": hi}
        if spec.array_length > 0:
            out = {
                "type": "array",
                "items": element,
                "minItems": spec.array_length,
                "maxItems": spec.array_length,
            }
        else:
            out = element
    description = [spec.mavtype + (f"[{spec.array_length}]" if spec.array_length else "")]
    if spec.unit:
        description.append(f"unit {spec.unit}")
        out["x-unit"] = spec.unit
    if spec.enum:
        description.append(f"{'bitmask' if spec.display == 'bitmask' else 'enum'} {spec.enum}")
        out["x-mavlink-enum"] = spec.enum
    out["description"] = ", ".join(description)
    return out


@cache
def message_schema(name: str) -> dict[str, Any]:
    """JSON schema of the decoded-message topic ``/mavlink/{rx,tx}/<name>``.

    Raises:
        KeyError: ``name`` is not a message of pymavlink's dialect.
    """
    spec = message_spec_by_name(name)
    if spec is None:
        raise KeyError(f"unknown MAVLink message {name!r}")
    properties: dict[str, Any] = {f.name: _field_schema(f) for f in spec.fields}
    properties["_sysid"] = {"type": "integer", "minimum": 0, "maximum": 255, "description": "source system"}
    properties["_compid"] = {
        "type": "integer",
        "minimum": 0,
        "maximum": 255,
        "description": "source component",
    }
    properties["_seq"] = {"type": "integer", "minimum": 0, "maximum": 255, "description": "sequence number"}
    return {
        "$schema": JSON_SCHEMA_DIALECT,
        "title": f"mavlink.{spec.name}",
        "description": f"MAVLink message {spec.name} (id {spec.msgid}), decoded",
        "type": "object",
        "properties": properties,
        "required": list(properties),
    }


# --- frame decoding -----------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class DecodedFrame:
    """One decoded frame: its header, message name and JSON-ready fields.

    ``fields`` holds the message fields (non-finite floats are left as floats; encode with
    :func:`dumps`) plus ``_sysid``, ``_compid``, ``_seq``.
    """

    header: FrameHeader
    name: str
    fields: dict[str, Any]


def decode_frame(raw: bytes) -> DecodedFrame:
    """Decode one whole frame (no CRC or signature check: see :func:`ucfas_mav.mavlink.codec.frame_crc_ok`).

    Raises:
        FrameDecodeError: not one whole frame, or a message id unknown to the dialect.
    """
    header, spec, t = unpack_frame(raw)
    fields = _json_builder(spec.msgid)(t, header[2], header[3], header[4])
    return DecodedFrame(FrameHeader(*header), spec.name, fields)


def frame_json(raw: bytes) -> tuple[HeaderValues, str, bytes]:
    """:func:`decode_frame` as (:func:`header_values`, name, :func:`dumps` JSON of the
    fields), no objects built: the recorder's hot path (the non-finite check runs on the
    unpacked numbers)."""
    header, spec, t = unpack_frame(raw)
    fields = _json_builder(spec.msgid)(t, header[2], header[3], header[4])
    if spec.has_float and (spec.has_string or not math.isfinite(sum(t))):
        return header, spec.name, dumps(fields)  # checked (NaN or infinity likely)
    return header, spec.name, orjson.dumps(fields)


def fields_of_message(msg: Any) -> dict[str, Any]:
    """The JSON-ready fields of a pymavlink message object (as :func:`decode_frame` gives)."""
    spec = message_spec(msg.get_msgId())
    if spec is None:
        raise FrameDecodeError(f"unknown MAVLink message id {msg.get_msgId()}")
    out: dict[str, Any] = {}
    for field in spec.fields:
        value = getattr(msg, field.name)
        if field.is_string and isinstance(value, bytes):
            value = value.split(b"\x00", 1)[0].decode("ascii", errors="replace")
        elif isinstance(value, (list, tuple, bytes, bytearray)):
            value = list(value)
        out[field.name] = value
    out["_sysid"] = msg.get_srcSystem()
    out["_compid"] = msg.get_srcComponent()
    out["_seq"] = msg.get_seq()
    return out


def normalize_fields(fields: dict[str, Any]) -> dict[str, Any]:
    """Fields as they read back from JSON (non-finite floats as strings) for comparisons."""
    return json.loads(dumps(fields))


# --- fixed schemas ------------------------------------------------------------------

_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
_VECTOR3 = {
    "title": "foxglove.Vector3",
    "type": "object",
    "properties": {"x": {"type": "number"}, "y": {"type": "number"}, "z": {"type": "number"}},
}
_QUATERNION = {
    "title": "foxglove.Quaternion",
    "type": "object",
    "properties": {
        "x": {"type": "number"},
        "y": {"type": "number"},
        "z": {"type": "number"},
        "w": {"type": "number"},
    },
}
_POSE = {
    "title": "foxglove.Pose",
    "type": "object",
    "properties": {"position": _VECTOR3, "orientation": _QUATERNION},
}

FOXGLOVE_FRAME_TRANSFORM: dict[str, Any] = {
    "title": "foxglove.FrameTransform",
    "description": "A transform between two reference frames in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": _VECTOR3,
        "rotation": _QUATERNION,
    },
}
FOXGLOVE_POSE_IN_FRAME: dict[str, Any] = {
    "title": "foxglove.PoseInFrame",
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE},
}
FOXGLOVE_POSES_IN_FRAME: dict[str, Any] = {
    "title": "foxglove.PosesInFrame",
    "description": "An array of timestamped poses for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "poses": {"type": "array", "items": _POSE},
    },
}
FOXGLOVE_LOG: dict[str, Any] = {
    "title": "foxglove.Log",
    "description": "A log message",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "level": {
            "oneOf": [
                {"title": title, "const": value}
                for value, title in enumerate(("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL"))
            ]
        },
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    },
}

RAW_FRAME_SCHEMA: dict[str, Any] = {
    "$schema": JSON_SCHEMA_DIALECT,
    "title": "ucfas.MavlinkRawFrame",
    "description": "One MAVLink frame, byte-exact, as sent (tx) or received (rx) by this host",
    "type": "object",
    "properties": {
        "dir": {"enum": ["rx", "tx"]},
        "msgid": {"type": "integer", "minimum": 0},
        "name": {"type": "string", "description": "message name, '' if unknown to the dialect"},
        "sysid": {"type": "integer", "minimum": 0, "maximum": 255},
        "compid": {"type": "integer", "minimum": 0, "maximum": 255},
        "seq": {"type": "integer", "minimum": 0, "maximum": 255},
        "len": {"type": "integer", "minimum": 0, "description": "payload length on the wire [bytes]"},
        "frame_b64": {"type": "string", "contentEncoding": "base64"},
    },
    "required": ["dir", "msgid", "name", "sysid", "compid", "seq", "len", "frame_b64"],
}

#: Bytes the MAVLink parser rejected (bad CRC, bad signature, garbage), byte-exact.
REJECTED_SCHEMA: dict[str, Any] = {
    "$schema": JSON_SCHEMA_DIALECT,
    "title": "ucfas.MavlinkRejected",
    "description": "Bytes this host received (rx) that the MAVLink parser rejected, byte-exact",
    "type": "object",
    "properties": {
        "dir": {"enum": ["rx", "tx"]},
        "reason": {"type": "string", "description": "the parser's reason (bad CRC, bad signature, ...)"},
        "msgid": {"type": "integer", "minimum": 0, "description": "from the header; 0 if none"},
        "sysid": {"type": "integer", "minimum": 0, "maximum": 255},
        "compid": {"type": "integer", "minimum": 0, "maximum": 255},
        "seq": {"type": "integer", "minimum": 0, "maximum": 255},
        "bytes_b64": {"type": "string", "contentEncoding": "base64"},
    },
    "required": ["dir", "reason", "msgid", "sysid", "compid", "seq", "bytes_b64"],
}


HEARTBEAT_BELIEVED_SCHEMA: dict[str, Any] = {
    "$schema": JSON_SCHEMA_DIALECT,
    "title": "ucfas.HeartbeatBelieved",
    "description": "A HEARTBEAT of the vehicle's ids the bridge believed (its status followed it); "
    "the frame is the /mavlink/rx/HEARTBEAT message with this _seq and publish time",
    "type": "object",
    "properties": {
        "seq": {"type": "integer", "minimum": -1, "maximum": 255,
                "description": "the frame's sequence number"},
        "how": {"enum": ["first", "in sequence", "held"],
                "description": "first: chose the vehicle; in sequence: continues its frame stream; "
                "held: every heartbeat of its ids showed it for the gate's hold time"},
        "armed": {"type": "boolean"},
        "base_mode": {"type": "integer", "minimum": 0},
        "custom_mode": {"type": "integer", "minimum": 0},
        "system_status": {"type": "integer", "minimum": 0},
    },
    "required": ["seq", "how", "armed", "base_mode", "custom_mode", "system_status"],
}


def _vec3(description: str) -> dict[str, Any]:
    return {"type": "array", "items": FLOAT_SCHEMA, "minItems": 3, "maxItems": 3, "description": description}


_STATE_SCHEMA = {
    "type": "object",
    "properties": {
        "time_s": {**FLOAT_SCHEMA, "description": "vehicle time [s]"},
        "position_ned_m": _vec3("position NED [m]"),
        "velocity_ned_mps": _vec3("velocity NED [m/s]"),
        "euler_rad": _vec3("Z-Y-X roll, pitch, yaw of FRD in NED [rad]"),
        "rates_frd_radps": _vec3("body rates FRD [rad/s]"),
    },
}
_REFERENCE_SCHEMA = {
    "type": "object",
    "properties": {
        "time_s": {**FLOAT_SCHEMA, "description": "reference time [s]"},
        "position_ned_m": _vec3("NED [m]"),
        "velocity_ned_mps": _vec3("NED [m/s]"),
        "acceleration_ned_mps2": _vec3("NED [m/s^2]"),
        "jerk_ned_mps3": _vec3("NED [m/s^3]"),
        "snap_ned_mps4": _vec3("NED [m/s^4]"),
        "yaw_rad": {**FLOAT_SCHEMA, "description": "[rad]"},
        "yaw_rate_radps": {**FLOAT_SCHEMA, "description": "[rad/s]"},
        "yaw_accel_radps2": {**FLOAT_SCHEMA, "description": "[rad/s^2]"},
    },
}

STEP_SCHEMA: dict[str, Any] = {
    "$schema": JSON_SCHEMA_DIALECT,
    "title": "ucfas.Step",
    "description": "One control step of the bridge: state, reference, command, internals, timing",
    "type": "object",
    "properties": {
        "step": {"type": "integer", "minimum": 0},
        "phase": {"type": "string"},
        "time_s": {**FLOAT_SCHEMA, "description": "vehicle time of the state [s]"},
        "state": _STATE_SCHEMA,
        "reference": _REFERENCE_SCHEMA,
        "command": {
            "type": "object",
            "properties": {
                "thrust_n": {**FLOAT_SCHEMA, "description": "collective thrust [N]"},
                "torque_frd_nm": _vec3("body torque FRD [N m]"),
            },
        },
        "limits": {"type": "integer", "minimum": 0, "description": "ucfas_mav.core.types.Limit bit set"},
        "limit_names": {"type": "array", "items": {"type": "string"}},
        "diagnostics": {
            "anyOf": [{"type": "object"}, {"type": "null"}],
            "description": "controller internals (u0, u0_dot, u0_ddot, u1, u2, ...) or null",
        },
        "diagnostics_type": {"anyOf": [{"type": "string"}, {"type": "null"}]},
        "error": {
            "type": "object",
            "properties": {
                "position_ned_m": _vec3("state minus reference, NED [m]"),
                "yaw_rad": {**FLOAT_SCHEMA, "description": "state minus reference yaw, wrapped [rad]"},
            },
        },
        "timing": {
            "type": "object",
            "properties": {
                "state_received_ns": {"type": "integer", "description": "host time [ns since epoch]"},
                "setpoint_sent_ns": {"type": "integer", "description": "host time [ns since epoch]"},
                "latency_s": {**FLOAT_SCHEMA, "description": "state received to setpoint sent [s]"},
                "compute_s": {**FLOAT_SCHEMA, "description": "controller compute time [s]"},
                "state_age_s": {**FLOAT_SCHEMA, "description": "age of the state when used [s]"},
            },
        },
    },
    "required": ["step", "phase", "time_s", "state", "reference", "command", "limits", "timing"],
}


def schema_bytes(schema: dict[str, Any]) -> bytes:
    """Schema serialized for an MCAP Schema record."""
    return json.dumps(schema, separators=(",", ":"), sort_keys=False).encode()

