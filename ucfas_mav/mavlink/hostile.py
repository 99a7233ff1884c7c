"""A seeded generator of hostile MAVLink traffic (I/O-free): what a tester fires at a link.

:class:`HostileTraffic` yields UDP datagrams, one kind at a time, cycling through:

* ``garbage``: random bytes (MAVLink start bytes included at random);
* ``truncated``: a valid frame cut short;
* ``bad_crc``: a valid frame with its checksum flipped;
* ``unknown_id``: a well-formed MAVLink 2 frame of a message id outside the dialect;
* ``wrong_target``: a valid command addressed to another system;
* ``signed_garbage``: the MAVLink 2 signed flag with a random signature block;
* ``oversize``: a datagram far larger than any frame (several kB, start bytes inside);
* ``command``: COMMAND_LONG or COMMAND_INT of every MAV_CMD id in the dialect, one
  parameter (or all) set to an out-of-range value (NaN, +-Inf, +-1e38, 3e9, -5, 70000, ...);
* ``param``: parameter floods (PARAM_REQUEST_LIST, PARAM_REQUEST_READ of random indices
  and names, PARAM_SET of random names and out-of-range values).

``exclude_commands`` leaves out command ids whose effect does not depend on their
parameters (e.g. NAV_LAND in flight: that is a pilot's command, not hostile input).
The same seed gives the same datagrams.
"""

from __future__ import annotations

import os
import random
import struct
from collections.abc import Iterable, Iterator

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

#: Values no command parameter should ever be trusted with.
EXTREMES = (
    float("nan"), float("inf"), float("-inf"), 1e38, -1e38, 3e9, -3e9, -5.0, 70000.0, 65536.0,
    2.0**31, -(2.0**31) - 1, 2.0**32, 0.5, -1.0,
)
KINDS = (
    "garbage", "truncated", "bad_crc", "unknown_id", "wrong_target", "signed_garbage", "oversize",
    "command", "command", "command", "param",
)
_COMMAND_IDS = tuple(
    sorted(
        v
        for k, v in vars(mavlink2).items()
        if k.startswith("MAV_CMD_") and isinstance(v, int) and 0 <= v <= 0xFFFF
    )
)


class HostileTraffic:
    """Seeded hostile datagrams (see the module docstring).

    Args:
        seed: seed of every choice.
        source_system, source_component: the ids the frames claim to come from.
        target_system, target_component: the victim's ids (``wrong_target`` uses others).
        exclude_commands: command ids never generated.
    """

    def __init__(
        self,
        seed: int = 0,
        *,
        source_system: int = 250,
        source_component: int = 190,
        target_system: int = 1,
        target_component: int = 1,
        exclude_commands: Iterable[int] = (),
    ) -> None:
        self.rng = random.Random(f"ucfas-hostile:{seed}")
        self.mav = mavlink2.MAVLink(None, source_system, source_component)
        self.target = (target_system, target_component)
        excluded = set(exclude_commands)
        self.commands = tuple(c for c in _COMMAND_IDS if c not in excluded)
        self.counts: dict[str, int] = dict.fromkeys(KINDS, 0)

    def _pack(self, msg: mavlink2.MAVLink_message) -> bytes:
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return buf

    def _command(self, target: tuple[int, int] | None = None) -> mavlink2.MAVLink_message:
        rng = self.rng
        cmd = rng.choice(self.commands)
        if rng.random() < 0.2:
            params = [rng.choice(EXTREMES) for _ in range(7)]
        else:
            params = [0.0] * 7
            params[rng.randrange(7)] = rng.choice(EXTREMES)
        ts, tc = target or self.target
        if rng.random() < 0.5:
            return mavlink2.MAVLink_command_long_message(ts, tc, cmd, rng.randrange(256), *params)
        x, y = rng.randrange(-(2**31), 2**31), rng.randrange(-(2**31), 2**31)
        return mavlink2.MAVLink_command_int_message(
            ts, tc, rng.randrange(256), cmd, 0, 0, *params[:4], x, y, params[6]
        )

    def _param(self) -> mavlink2.MAVLink_message:
        rng = self.rng
        ts, tc = self.target
        k = rng.randrange(3)
        name = bytes(rng.randrange(33, 127) for _ in range(rng.randrange(1, 17)))
        if k == 0:
            return mavlink2.MAVLink_param_request_list_message(ts, tc)
        if k == 1:
            return mavlink2.MAVLink_param_request_read_message(ts, tc, name, rng.randrange(-32768, 32768))
        return mavlink2.MAVLink_param_set_message(ts, tc, name, rng.choice(EXTREMES), rng.randrange(256))

    def datagram(self) -> bytes:
        """The next hostile datagram."""
        rng = self.rng
        kind = rng.choice(KINDS)
        self.counts[kind] += 1
        if kind in ("garbage", "oversize"):
            n = rng.randrange(1, 300) if kind == "garbage" else rng.randrange(2000, 8000)
            data = bytearray(rng.randbytes(n))
            for _ in range(max(1, n // 50)):  # start bytes inside, so parsers try to sync
                data[rng.randrange(n)] = rng.choice((0xFD, 0xFE))
            return bytes(data)
        if kind == "command":
            return self._pack(self._command())
        if kind == "param":
            return self._pack(self._param())
        if kind == "wrong_target":
            return self._pack(self._command((rng.randrange(2, 255), rng.randrange(0, 256))))
        frame = bytearray(self._pack(self._command()))
        if kind == "truncated":
            return bytes(frame[: rng.randrange(1, len(frame))])
        if kind == "bad_crc":
            frame[-1] ^= 1 + rng.randrange(255)
            return bytes(frame)
        if kind == "unknown_id":
            mid = rng.choice([m for m in (0xABCDE, 0xFFFFFF, 60000, 12345) if m not in mavlink2.mavlink_map])
            payload = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))
            hdr = struct.pack("<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 250, 190, mid & 0xFFFF, mid >> 16)
            return hdr + payload + bytes((rng.randrange(256), rng.randrange(256)))
        # signed_garbage: the signed flag and 13 bytes of made-up link id, timestamp, signature
        frame[2] |= mavlink2.MAVLINK_IFLAG_SIGNED
        return bytes(frame) + bytes(rng.randrange(256) for _ in range(13))

    def __iter__(self) -> Iterator[bytes]:
        while True:
            yield self.datagram()


__all__ = ["EXTREMES", "KINDS", "HostileTraffic"]
