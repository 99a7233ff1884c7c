"""The host clock: nanoseconds since the Unix epoch that never step.

Every host-side time stamp of the project (a frame's receive and send time, the log's
times, the bridge's latency, the telemetry filter's estimate of the vehicle's clock,
TIMESYNC) reads this clock. It is the monotonic clock moved once, when this module is
imported, onto the epoch: it reads like :func:`time.time_ns` but a step of the wall clock
during a flight (an NTP correction, ``date -s``, a virtual machine's clock being set) does
not move it. With :func:`time.time_ns`, a wall clock stepped back by a second in flight
makes every later state look a second ahead of the vehicle's clock, and the bridge refuses
them all as a time jump.

The price: over a long run the host clock can drift from the wall clock by what NTP steps
away; a log's absolute times are then off by that much, its intervals are not.
"""

from __future__ import annotations

import time

_EPOCH_MINUS_MONOTONIC_NS = time.time_ns() - time.monotonic_ns()


def host_time_ns() -> int:
    """Now on the host clock [ns since the Unix epoch, monotonic]."""
    return time.monotonic_ns() + _EPOCH_MINUS_MONOTONIC_NS
