"""The codec under made-up message ids: nothing is kept per id it does not know."""

from __future__ import annotations

from ucfas_mav.mavlink import codec


def test_unknown_message_ids_do_not_grow_the_codec_s_definitions() -> None:
    """A hostile sender makes up message ids (24 bits): asking for them keeps nothing."""
    codec.message_spec(30)
    before = len(codec._SPECS)
    assert all(codec.message_spec(0xF00000 + k) is None for k in range(5000))
    assert len(codec._SPECS) == before and codec.message_spec(30).name == "ATTITUDE"
