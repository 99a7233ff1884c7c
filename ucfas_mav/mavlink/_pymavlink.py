"""The one module that reaches past pymavlink's public API; private to :mod:`ucfas_mav.mavlink`.

Two things have no public API in pymavlink 2.4.x (``generator/mavgen_python.py``, the
generated ``dialects/v20/*.py``), and each has a public fallback used when a release changes
the internals:

* :func:`reset_parser`: forget a partial frame in the streaming parser. A UDP datagram is a
  unit: the truncated tail of one must not swallow the next datagram's first frame (with
  signing that destroyed genuine frames). 2.4.x keeps the pending bytes in ``buf``,
  ``buf_index`` and ``expected_length``; without them a fresh parser is built with the same
  ids, the same ``signing`` state object (keys, stream timestamps) and the same settings.
* :func:`char_field_bytes`: the bytes of a ``char[N]`` field as given to the constructor, the
  bytes pymavlink's own ``pack`` sends (2.4.x keeps them as ``_<name>_raw``; the public
  ``str`` attribute is cut at the first NUL and decoded with replacement). The fallback
  encodes the public attribute, which is the same for every ASCII string without a NUL.

Signing has its own checked replacement in :mod:`ucfas_mav.mavlink.signing`.
"""

from __future__ import annotations

import sys
from typing import Any

_PARSER_STATE = ("buf", "buf_index", "expected_length")


def reset_parser(mav: Any) -> Any:
    """Drop the bytes of a partial frame held by pymavlink parser ``mav``; the parser to use next.

    Returns ``mav`` itself after clearing its state (pymavlink 2.4.x), or a new ``MAVLink`` of the
    same class, ids, signing state and settings when the internals are not as expected.
    """
    if all(hasattr(mav, name) for name in _PARSER_STATE) and hasattr(type(mav), "parse_char"):
        mav.buf = bytearray()
        mav.buf_index = 0
        mav.expected_length = _header_len_v1(mav) + 2
        return mav
    fresh = type(mav)(getattr(mav, "file", None), mav.srcSystem, mav.srcComponent)
    for name in ("signing", "robust_parsing", "seq", "mavlink20", "send_callback", "send_callback_args",
                 "send_callback_kwargs"):
        if hasattr(mav, name):
            setattr(fresh, name, getattr(mav, name))
    return fresh


def _header_len_v1(mav: Any) -> int:
    return int(getattr(sys.modules.get(type(mav).__module__), "HEADER_LEN_V1", 6))


def char_field_bytes(msg: Any, name: str) -> bytes:
    """The wire bytes of ``char[N]`` field ``name`` of pymavlink message ``msg`` (before padding)."""
    raw = getattr(msg, f"_{name}_raw", None)
    if isinstance(raw, (bytes, bytearray)):
        return bytes(raw)
    value = getattr(msg, name)
    return value.encode("ascii", "replace") if isinstance(value, str) else bytes(value)
