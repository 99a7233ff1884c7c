"""The one MAVLink codec decodes and packs every message of the dialect exactly as pymavlink does,
signed and unsigned, and its records carry the frame's facts explicitly."""

from __future__ import annotations

import math
import pickle
import random
import struct
import time
from typing import Any

import pytest

from ucfas_mav.core import clock
from ucfas_mav.mavlink import codec
from ucfas_mav.mavlink.codec import FRAME_ATTRIBUTES, INT_RANGES, mavlink

_F32 = struct.Struct("<f")


def _value(rng: random.Random, mavtype: str) -> Any:
    if mavtype == "float":
        x = rng.choice([0.0, -0.0, math.nan, math.inf, rng.uniform(-1e6, 1e6), 1e-38])
        return _F32.unpack(_F32.pack(x))[0]
    if mavtype == "double":
        return rng.choice([0.0, math.nan, -math.inf, rng.uniform(-1e12, 1e12)])
    lo, hi = INT_RANGES[mavtype]
    return rng.choice([0, lo, hi, rng.randint(lo, hi)])


def _random_message(cls: type, rng: random.Random) -> Any:
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    args: list[Any] = []
    for name, mavtype in zip(cls.fieldnames, cls.fieldtypes):
        n = lengths.get(name, 0)
        if mavtype == "char":
            size = n or 1
            text = "".join(rng.choice("ABCxyz_019 ") for _ in range(rng.randint(0, size)))
            args.append(text.encode())
        elif n:
            args.append([_value(rng, mavtype) for _ in range(n)])
        else:
            args.append(_value(rng, mavtype))
    return cls(*args)


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and math.isnan(a):
        return isinstance(b, float) and math.isnan(b)
    if isinstance(a, (list, tuple)):
        return isinstance(b, tuple) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    return a == b and type(a) is type(b)


def _sender(signed: bool) -> Any:
    mav = mavlink.MAVLink(None, 42, 191)
    if signed:
        mav.signing.secret_key = bytes(range(32))
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 3
        mav.signing.timestamp = 1_000_000
    return mav


@pytest.mark.parametrize("signed", [False, True])
def test_every_message_decodes_as_pymavlink_decodes_it(signed: bool) -> None:
    rng = random.Random(11 + signed)
    sender = _sender(signed)
    checked = 0
    for msgid, cls in sorted(mavlink.mavlink_map.items()):
        for _ in range(2):
            msg = _random_message(cls, rng)
            sender.seq = rng.randrange(256)
            try:
                raw = bytes(msg.pack(sender))
            except (struct.error, OverflowError):
                continue
            rx = mavlink.MAVLink(None)
            rx.robust_parsing = True
            if signed:
                rx.signing.secret_key = bytes(range(32))
            ref = rx.parse_buffer(raw)[0]
            assert ref.get_msgId() == msgid, ref
            got = codec.decode(raw, 123, signed=signed, src_addr=("h", 1))
            assert got is not None, cls.msgname
            assert type(got).msgname == got.msgname == cls.msgname and got.msgid == msgid
            for name in cls.fieldnames:
                assert _same(getattr(ref, name), getattr(got, name)), (cls.msgname, name)
            h = ref.get_header()
            assert (got.sysid, got.compid, got.frame_seq) == (h.srcSystem, h.srcComponent, h.seq)
            assert (got.rx_ns, got.signed, got.src_addr, got.raw) == (123, signed, ("h", 1), raw)
            assert list(got.fields()) == list(cls.fieldnames)
            if not signed:
                # and packing the pymavlink message gives pymavlink's bytes
                assert codec.pack(msg, h.seq, 42, 191) == raw, cls.msgname
            checked += 1
    assert checked > 1.5 * len(mavlink.mavlink_map)


def test_decode_refuses_what_is_not_one_good_frame() -> None:
    sender = _sender(False)
    raw = bytes(sender.heartbeat_encode(6, 8, 0, 0, 4).pack(sender))
    bad = bytearray(raw)
    bad[-1] ^= 1
    assert codec.decode(raw) is not None
    assert codec.decode(bytes(bad)) is None  # CRC
    assert codec.decode(bytes(bad), check_crc=False) is not None
    assert codec.decode(raw[:-1]) is None  # truncated
    assert codec.decode(raw + raw) is None  # two frames
    assert codec.decode(b"\xfe" + raw[1:]) is None  # MAVLink 1 marker, wrong length
    unknown = bytearray(raw)
    unknown[7] = 0xFF
    unknown[8] = 0xFF  # msgid 65535 + ...: not in the dialect
    assert codec.decode(bytes(unknown), check_crc=False) is None
    assert codec.split(raw + raw) == [(0, len(raw), 0), (len(raw), 2 * len(raw), 0)]
    assert codec.split(raw + raw[:5]) is None
    signed = _sender(True)
    assert codec.split(bytes(signed.heartbeat_encode(6, 8, 0, 0, 4).pack(signed))) is None


def test_records_are_immutable_plain_values() -> None:
    sender = _sender(False)
    raw = bytes(sender.attitude_encode(7, 0.5, 0.25, 0.0, 0.0, 0.0, 1.0).pack(sender))
    m = codec.decode(raw, 99)
    assert m is not None and m.roll == 0.5 and m.time_boot_ms == 7
    with pytest.raises(AttributeError):
        m.roll = 1.0  # type: ignore[misc]
    assert pickle.loads(pickle.dumps(m)) == m
    assert "ATTITUDE(time_boot_ms=7" in repr(m)
    for spec in (codec.message_spec(i) for i in mavlink.mavlink_map):
        assert spec is not None and not set(spec.record.fieldnames) & set(FRAME_ATTRIBUTES)


def test_crc_is_pymavlinks_x25() -> None:
    from pymavlink.generator import mavcrc

    rng = random.Random(3)
    for n in (0, 1, 7, 100, 280):
        buf = bytes(rng.randrange(256) for _ in range(n))
        assert codec.crc16(buf) == mavcrc.x25crc(buf).crc


def test_link_returns_records_with_the_receive_time(tmp_path: Any) -> None:
    """Over real UDP: the bridge's link hands out the codec's records, stamped on receipt."""
    import socket

    from ucfas_mav.mavlink.link import MavLink

    with MavLink("udpin:127.0.0.1:0", heartbeat=False) as link:
        port = link.local_port
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sender = _sender(False)
        att = bytes(sender.attitude_encode(5, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(sender))
        txt = bytes(sender.statustext_encode(4, b"hello").pack(sender))
        t0 = clock.host_time_ns()
        sock.sendto(att + txt, ("127.0.0.1", port))
        got: list[Any] = []
        deadline = time.monotonic() + 2.0
        while len(got) < 2 and time.monotonic() < deadline:
            got += link.recv(0.2)
        sock.close()
    assert [m.msgname for m in got] == ["ATTITUDE", "STATUSTEXT"]
    assert all(isinstance(m, codec.Message) and t0 <= m.rx_ns <= clock.host_time_ns() for m in got)
    assert got[0].time_boot_ms == 5 and got[1].text == "hello" and got[0].raw == att
    assert got[0].src_addr is not None and got[0].sysid == 42
