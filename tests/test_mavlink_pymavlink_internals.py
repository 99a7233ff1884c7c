"""The one module past pymavlink's public API: internals path and public fallback agree."""

from __future__ import annotations

from typing import Any

from ucfas_mav.mavlink import codec
from ucfas_mav.mavlink._pymavlink import char_field_bytes, reset_parser

mavlink = codec.mavlink


def _frame(mav: Any, seq_text: bytes = b"MPC_XY_P") -> bytes:
    return bytes(mavlink.MAVLink_param_value_message(seq_text, 0.95, 9, 400, 7).pack(mav))


class _NoInternals:
    """A pymavlink ``MAVLink`` as a release without the 2.4.x parser fields would look."""

    def __init__(self, file: Any, src_system: int, src_component: int) -> None:
        self.file = file
        self.srcSystem = src_system
        self.srcComponent = src_component
        self.signing = object()
        self.robust_parsing = False
        self.seq = 0


def test_reset_parser_drops_a_partial_frame_in_place_with_this_pymavlink() -> None:
    tx = mavlink.MAVLink(None, 1, 1)
    rx = mavlink.MAVLink(None, 255, 190)
    rx.robust_parsing = True
    whole = _frame(tx)
    assert rx.parse_buffer(whole[:9]) in (None, [])  # a datagram cut inside the header
    assert rx.buf_len() > 0
    assert reset_parser(rx) is rx  # the internals are as expected: no fallback taken
    assert rx.buf_len() == 0
    msgs = rx.parse_buffer(_frame(tx))
    assert [m.get_type() for m in msgs] == ["PARAM_VALUE"]
    # without the reset the next frame would have been swallowed or rejected with the tail
    rx2 = mavlink.MAVLink(None, 255, 190)
    rx2.robust_parsing = True
    rx2.parse_buffer(whole[:9])
    assert [m.get_type() for m in rx2.parse_buffer(_frame(tx)) or ()] != ["PARAM_VALUE"]


def test_reset_parser_fallback_builds_a_fresh_parser_with_the_same_state() -> None:
    old = _NoInternals("file", 7, 9)
    old.robust_parsing = True
    old.seq = 41
    new = reset_parser(old)
    assert new is not old and type(new) is _NoInternals
    carried = (new.file, new.srcSystem, new.srcComponent, new.seq, new.robust_parsing)
    assert carried == ("file", 7, 9, 41, True)
    assert new.signing is old.signing  # keys and stream timestamps carry over


def test_char_field_bytes_internals_and_fallback_agree_for_ascii() -> None:
    msg = mavlink.MAVLink_param_value_message(b"MPC_XY_P", 0.95, 9, 400, 7)
    assert char_field_bytes(msg, "param_id") == b"MPC_XY_P"

    class Public:  # a message as a release without ``_<name>_raw`` would give it
        param_id = "MPC_XY_P"

    assert char_field_bytes(Public(), "param_id") == b"MPC_XY_P"


def test_char_field_bytes_keeps_bytes_after_a_nul_as_pymavlink_packs_them() -> None:
    raw = b"AB\x00CD"
    msg = mavlink.MAVLink_statustext_message(6, raw)
    assert msg.text == "AB"
    assert char_field_bytes(msg, "text") == raw
    mav = mavlink.MAVLink(None, 1, 1)
    assert codec.pack(msg, 0, 1, 1) == bytes(msg.pack(mav))
