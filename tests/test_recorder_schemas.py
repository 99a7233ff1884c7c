"""ucfas_mav.log.schemas: the fast frame decoder against pymavlink for every message of the
dialect, CRC checks, generated jsonschemas (valid, with types, lengths, units, enums) and
the JSON convention for non-finite floats."""

from __future__ import annotations

import json
import math
import os
import random
import struct

import pytest

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil

from ucfas_mav.log import schemas
from ucfas_mav.mavlink import codec

mavlink = mavutil.mavlink


def _frame_v2(msgid: int, payload: bytes, seq: int, truncate: bool) -> bytes:
    cls = mavlink.mavlink_map[msgid]
    if truncate:
        payload = payload.rstrip(b"\x00") or payload[:1]
    header = bytes([0xFD, len(payload), 0, 0, seq, 42, 17, msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16])
    crc_buf = bytearray(header[1:] + payload)
    crc_buf.append(cls.crc_extra)
    return header + payload + struct.pack("<H", mavlink.x25crc(crc_buf).crc)


def _frame_v1(msgid: int, payload: bytes, seq: int) -> bytes:
    cls = mavlink.mavlink_map[msgid]
    header = bytes([0xFE, len(payload), seq, 42, 17, msgid])
    crc_buf = bytearray(header[1:] + payload)
    crc_buf.append(cls.crc_extra)
    return header + payload + struct.pack("<H", mavlink.x25crc(crc_buf).crc)


def _payload(rng: random.Random, msgid: int) -> bytes:
    size = mavlink.mavlink_map[msgid].unpacker.size
    return bytes(rng.randrange(256) for _ in range(size))


def test_decoder_equals_pymavlink_for_every_message() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    rng = random.Random(20261212)
    parser = mavlink.MAVLink(None)
    checked = 0
    for msgid, cls in mavlink.mavlink_map.items():
        validator = jsonschema.Draft202012Validator(schemas.message_schema(cls.msgname))
        frames = [_frame_v2(msgid, _payload(rng, msgid), 7, truncate) for truncate in (False, True)]
        if msgid < 256:
            frames.append(_frame_v1(msgid, _payload(rng, msgid), 9))
        for raw in frames:
            assert codec.frame_crc_ok(raw)
            ours = schemas.decode_frame(raw)
            theirs = parser.decode(bytearray(raw))
            assert ours.name == theirs.get_type() == cls.msgname
            assert ours.header.msgid == msgid and ours.header.sysid == 42 and ours.header.compid == 17
            fields = schemas.normalize_fields(ours.fields)
            assert fields == schemas.normalize_fields(schemas.fields_of_message(theirs)), cls.msgname
            validator.validate(fields)
            # the recorder's hot path: the same header, name and JSON bytes, never a null
            header, name, data = schemas.frame_json(raw)
            assert codec.FrameHeader(*header) == ours.header and name == ours.name
            assert data == schemas.dumps(ours.fields) and b"null" not in data
            assert json.loads(data) == fields
            checked += 1
    assert checked > 400


def test_bad_frames() -> None:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    raw = bytes(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(mav))
    assert codec.frame_crc_ok(raw)
    assert not codec.frame_crc_ok(raw[:-1] + bytes([raw[-1] ^ 1]))
    assert not codec.frame_crc_ok(raw[:-1])
    with pytest.raises(codec.FrameDecodeError, match="does not match its header"):
        schemas.decode_frame(raw + b"\x00")
    with pytest.raises(codec.FrameDecodeError, match="start byte"):
        schemas.decode_frame(b"\x00" * 12)
    unknown = bytes([0xFD, 1, 0, 0, 0, 1, 1, 0xFF, 0xFF, 0x7F, 0, 0, 0])
    with pytest.raises(codec.FrameDecodeError, match="unknown MAVLink message id"):
        schemas.decode_frame(unknown)
    # signed frames decode (the signature is not the recorder's business)
    signer = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    signer.signing.secret_key = bytes(32)
    signer.signing.sign_outgoing = True
    signed = bytes(mavlink.MAVLink_heartbeat_message(2, 12, 0, 0, 3, 3).pack(signer))
    assert len(signed) == len(raw) + 13
    assert schemas.decode_frame(signed).header.signed and codec.frame_crc_ok(signed)


def test_generated_schemas_are_valid_and_carry_the_definition() -> None:
    jsonschema = pytest.importorskip("jsonschema")
    # the generator is uniform: a sample of messages covers every field kind (the metaschema
    # check is slow); every message's decoded random payload is validated in the test above
    names = list(codec.message_names())
    assert len(names) == len(mavlink.mavlink_map)
    for name in [
        *names[::10],
        "FILE_TRANSFER_PROTOCOL",
        "STATUSTEXT",
        "HEARTBEAT",
        "SET_ACTUATOR_CONTROL_TARGET",
    ]:
        jsonschema.Draft202012Validator.check_schema(schemas.message_schema(name))
    att = schemas.message_schema("ATTITUDE")["properties"]
    assert att["roll"]["x-unit"] == "rad" and att["time_boot_ms"]["maximum"] == 2**32 - 1
    assert att["roll"]["anyOf"][0] == {"type": "number"}
    hb = schemas.message_schema("HEARTBEAT")["properties"]
    assert (
        hb["base_mode"]["x-mavlink-enum"] == "MAV_MODE_FLAG" and "bitmask" in hb["base_mode"]["description"]
    )
    assert hb["type"]["x-mavlink-enum"] == "MAV_TYPE"
    st = schemas.message_schema("STATUSTEXT")["properties"]["text"]
    assert st["type"] == "string" and st["maxLength"] == 50
    ctl = schemas.message_schema("SET_ACTUATOR_CONTROL_TARGET")["properties"]["controls"]
    assert ctl["type"] == "array" and ctl["minItems"] == ctl["maxItems"] == 8
    ftp = schemas.message_schema("FILE_TRANSFER_PROTOCOL")["properties"]["payload"]
    assert ftp["items"] == {"type": "integer", "minimum": 0, "maximum": 255} and ftp["maxItems"] == 251
    for schema in (
        schemas.FOXGLOVE_FRAME_TRANSFORM,
        schemas.FOXGLOVE_POSE_IN_FRAME,
        schemas.FOXGLOVE_POSES_IN_FRAME,
        schemas.FOXGLOVE_LOG,
        schemas.STEP_SCHEMA,
        schemas.RAW_FRAME_SCHEMA,
    ):
        jsonschema.Draft202012Validator.check_schema(schema)
    assert schemas.FOXGLOVE_LOG["title"] == "foxglove.Log"
    with pytest.raises(KeyError):
        schemas.message_schema("NO_SUCH_MESSAGE")


def test_non_finite_floats() -> None:
    values = [math.nan, math.inf, -math.inf, 0.1, -0.0, 1e308]
    text = schemas.dumps({"v": values, "nested": {"x": math.nan}, "s": "NaN in a string stays"})
    data = json.loads(text)  # strict JSON: parseable by any reader
    assert data["v"][:3] == ["NaN", "Infinity", "-Infinity"] and data["nested"]["x"] == "NaN"
    assert data["s"] == "NaN in a string stays"
    back = [schemas.decode_float(v) for v in data["v"]]
    assert math.isnan(back[0]) and back[1:3] == [math.inf, -math.inf]
    assert back[3:] == [0.1, -0.0, 1e308] and math.copysign(1.0, back[4]) == -1.0
    with pytest.raises(ValueError):
        schemas.decode_float("nan")
    assert b"NaN" not in schemas.dumps({"x": 1.0})


def test_raw_frame_json_is_compact_json_in_the_documented_key_order() -> None:
    from ucfas_mav.log.recorder import raw_frame_json

    mav = mavlink.MAVLink(None, srcSystem=3, srcComponent=4)
    raw = bytes(mavlink.MAVLink_attitude_message(5, 0.1, 0.2, 0.3, 0, 0, 0).pack(mav))
    header = codec.parse_header(raw)
    import base64

    expected = {
        "dir": "tx",
        "msgid": 30,
        "name": "ATTITUDE",
        "sysid": 3,
        "compid": 4,
        "seq": 0,
        "len": header.payload_len,
        "frame_b64": base64.b64encode(raw).decode(),
    }
    assert raw_frame_json("tx", header, "ATTITUDE", raw) == schemas.dumps(expected)
    none = raw_frame_json("rx", None, "", b"\x01\x02")
    assert json.loads(none) == {**dict.fromkeys(expected, 0), "dir": "rx", "name": "", "frame_b64": "AQI="}


def _random_tree(rng: random.Random, depth: int = 0) -> object:
    kind = rng.randrange(9 if depth < 3 else 6)
    if kind == 0:
        return struct.unpack("<d", rng.randbytes(8))[0]  # any double: NaN, inf, subnormal
    if kind == 1:
        return rng.choice(
            [0.0, -0.0, 1e-5, 1.865221076768872e-05, 5e-324, 1e16, 1e22, 1.7976931348623157e308]
        )
    if kind == 2:
        return rng.choice([0, -1, 2**53 + 1, 2**63 - 1, -(2**63), 2**64 - 1, True, False, None])
    if kind == 3:
        return rng.choice(
            ["", "NaN", "null", "offboard: ready \u2713", 'quote " and \\ backslash', "\x00\x1f"]
        )
    if kind in (4, 5):
        return struct.unpack("<f", rng.randbytes(4))[0]  # float32 widened, as MAVLink gives
    if kind in (6, 7):
        return [_random_tree(rng, depth + 1) for _ in range(rng.randrange(5))]
    return {f"k{i}": _random_tree(rng, depth + 1) for i in range(rng.randrange(5))}


def test_dumps_means_what_the_standard_library_means() -> None:
    """orjson writes some floats differently (``0.00001`` for ``1e-05``) and NaN as null:
    dumps must read back to exactly the tree the stdlib encoding gives, NaN as strings."""
    rng = random.Random(11)
    for _ in range(3000):
        tree = {"v": _random_tree(rng), "w": [_random_tree(rng) for _ in range(3)]}
        ours = schemas.dumps(tree)
        reference = schemas._dumps_stdlib(tree)
        assert json.loads(ours) == json.loads(reference), tree
        assert ours.count(b"null") == reference.count(b"null")
    nan_tree = {"x": [1.0, math.nan], "y": None}
    assert json.loads(schemas.dumps(nan_tree)) == {"x": [1.0, "NaN"], "y": None}
    assert schemas.dumps_finite({"a": (1.5, 2)}) == b'{"a":[1.5,2]}'


def test_dumps_falls_back_to_the_standard_library_for_what_orjson_refuses() -> None:
    np = pytest.importorskip("numpy")
    for tree in ({1: "int key"}, {"big": 2**70}, {"np": np.float64(0.1)}, {"np": [np.float64("nan")]}):
        assert json.loads(schemas.dumps(tree)) == json.loads(schemas._dumps_stdlib(tree))
    assert schemas.dumps({"big": -(2**70)}) == b'{"big":-1180591620717411303424}'
