"""A seeded model of an imperfect link: latency, jitter, loss, duplication, reordering.

I/O-free: :class:`ImpairedQueue` takes datagrams with the link clock's time [us] and hands
them back when they are due; the vehicle's transport (``sim_vehicle.mavlink_io``) wires one
queue per direction into its UDP send and receive, and chooses the clock (vehicle time in
lockstep, wall time in real time).

Model, per direction and per datagram (a UDP datagram is the unit a network loses):

* **loss** ``p``: dropped.
* **duplication** ``p``: a surviving datagram is delivered twice; the copy has its own delay.
* **latency** ``L`` and **jitter** ``J``: delay drawn uniformly from ``[L - J, L + J]``
  (clipped at 0). Delivery stays in order (a queue, as on a real network path): a datagram
  is never delivered before one queued earlier, so jitter alone does not reorder.
* **reordering** ``p``: a datagram is held back and delivered right after the next datagram
  of its direction (at the latest :data:`REORDER_MAX_HOLD_US` after its own due time).

Every datagram consumes the same five draws from its stream, so the outcome of datagram k
depends only on the seed, the direction, the stream and k. Two streams per direction, each
with its own order and reordering slot: one for traffic paced by the wall clock
(HEARTBEAT, TIMESYNC, SYSTEM_TIME only), one for the rest, so that in lockstep the
heartbeats (which follow the wall clock) never shift the draws or the delays of the state
and setpoint stream.
"""

from __future__ import annotations

import heapq
import math
import random
from dataclasses import asdict, dataclass, field
from typing import Any

from ucfas_mav.core.errors import UcfasError

#: A datagram held back for reordering goes out at the latest this long after its due time [us].
REORDER_MAX_HOLD_US = 100_000
#: Largest latency or jitter accepted [us] (10 s).
MAX_DELAY_US = 10_000_000


class ImpairmentError(UcfasError, ValueError):
    """An impairment parameter out of range (the message names it)."""


@dataclass(frozen=True, slots=True)
class ImpairmentSpec:
    """One direction of the link.

    Attributes:
        latency_us: mean one-way delay [us], 0..10 s.
        jitter_us: half-width of the uniform delay spread [us], 0..10 s.
        loss: probability a datagram is lost, [0, 1].
        duplicate: probability a datagram is delivered twice, [0, 1].
        reorder: probability a datagram is delivered after the next one, [0, 1].
    """

    latency_us: int = 0
    jitter_us: int = 0
    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0

    def __post_init__(self) -> None:
        for name in ("latency_us", "jitter_us"):
            v = getattr(self, name)
            if not isinstance(v, int) or not 0 <= v <= MAX_DELAY_US:
                raise ImpairmentError(f"{name} must be an integer in [0, {MAX_DELAY_US}], got {v!r}")
        for name in ("loss", "duplicate", "reorder"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.0 <= v <= 1.0):
                raise ImpairmentError(f"{name} must be a probability in [0, 1], got {v!r}")

    @property
    def active(self) -> bool:
        """False when this direction is a perfect link (nothing to model)."""
        return bool(self.latency_us or self.jitter_us or self.loss or self.duplicate or self.reorder)


@dataclass(frozen=True, slots=True)
class LinkImpairment:
    """Both directions of the link and the seed of its draws.

    Attributes:
        down: vehicle -> client (telemetry, acknowledgements).
        up: client -> vehicle (setpoints, commands).
        seed: seed of every draw (same seed, same datagram sequence: same outcome).
    """

    down: ImpairmentSpec = ImpairmentSpec()
    up: ImpairmentSpec = ImpairmentSpec()
    seed: int = 0

    @property
    def active(self) -> bool:
        """False when both directions are perfect (the vehicle then runs without the model)."""
        return self.down.active or self.up.active


@dataclass(slots=True)
class ImpairmentCounters:
    """What one direction did (all since start).

    Attributes:
        offered: datagrams handed to the link.
        lost: datagrams dropped.
        duplicated: extra copies made.
        reordered: datagrams held back behind the next one.
        delivered: datagrams delivered (copies included).
        delay_max_us: the longest delay a delivered datagram had [us].
    """

    offered: int = 0
    lost: int = 0
    duplicated: int = 0
    reordered: int = 0
    delivered: int = 0
    delay_max_us: int = 0

    def as_dict(self) -> dict[str, int]:
        """The counters as a JSON-ready dict."""
        return asdict(self)


@dataclass(slots=True)
class _Held:
    due_us: int
    sent_us: int
    item: Any


@dataclass(slots=True)
class _Stream:
    """One stream of draws with its own order (its datagrams never overtake each other)."""

    rng: random.Random
    last_due_us: int = 0
    held: _Held | None = None


@dataclass(slots=True)
class ImpairedQueue:
    """One direction of the impaired link (see the module docstring).

    Args:
        spec: the impairment of this direction.
        seed: the link's seed.
        name: the direction's name (``down`` / ``up``): part of the streams' seeds.
    """

    spec: ImpairmentSpec
    seed: int = 0
    name: str = "down"
    counters: ImpairmentCounters = field(default_factory=ImpairmentCounters)
    _heap: list[tuple[int, int, int, Any]] = field(default_factory=list)
    _seq: int = 0
    _main: _Stream = field(init=False)
    _wall: _Stream = field(init=False)

    def __post_init__(self) -> None:
        # String seeds go through SHA-512: the same on every platform and Python run.
        self._main = _Stream(random.Random(f"ucfas-link:{self.seed}:{self.name}:main"))
        self._wall = _Stream(random.Random(f"ucfas-link:{self.seed}:{self.name}:wall"))

    def _delay_us(self, u: float) -> int:
        s = self.spec
        return max(0, s.latency_us + round((2.0 * u - 1.0) * s.jitter_us))

    def _enqueue(self, st: _Stream, due_us: int, sent_us: int, item: Any) -> None:
        due_us = max(due_us, st.last_due_us)  # in order: a queue never overtakes itself
        st.last_due_us = due_us
        heapq.heappush(self._heap, (due_us, self._seq, sent_us, item))
        self._seq += 1

    def push(self, now_us: int, item: Any, *, wall_paced: bool = False, sent_us: int | None = None) -> None:
        """Offer one datagram to the link.

        Args:
            now_us: the link clock now [us].
            item: the datagram (any object; handed back unchanged by :meth:`pop_due`).
            wall_paced: traffic paced by the wall clock (drawn from its own stream).
            sent_us: when it entered the link [us] if earlier than ``now_us`` (delays count from it).
        """
        s = self.spec
        c = self.counters
        c.offered += 1
        st = self._wall if wall_paced else self._main
        rng = st.rng
        u_loss, u_dup, u_reorder, u_delay, u_delay2 = (
            rng.random(),
            rng.random(),
            rng.random(),
            rng.random(),
            rng.random(),
        )
        t0 = now_us if sent_us is None else min(sent_us, now_us)
        held = st.held
        if u_loss < s.loss:
            c.lost += 1
            return
        copies = [t0 + self._delay_us(u_delay)]
        if u_dup < s.duplicate:
            c.duplicated += 1
            copies.append(t0 + self._delay_us(u_delay2))
        copies.sort()
        if held is None and u_reorder < s.reorder:
            c.reordered += 1
            st.held = _Held(copies[0], t0, item)
            for due in copies[1:]:
                self._enqueue(st, due, t0, item)
            return
        for due in copies:
            self._enqueue(st, due, t0, item)
        if held is not None:  # behind the datagram that overtook it
            st.held = None
            self._enqueue(st, held.due_us, held.sent_us, held.item)

    def expedite(self, now_us: int) -> None:
        """Make everything in flight due now, in its order (a change of clock: what was sent
        on the old one must not decide when the traffic on the new one arrives)."""
        items = sorted(self._heap, key=lambda e: (e[0], e[1]))
        self._heap = []
        for st in (self._main, self._wall):
            if st.held is not None:
                items.append((now_us, self._seq, st.held.sent_us, st.held.item))
                self._seq += 1
                st.held = None
            st.last_due_us = now_us
        for due, seq, sent, item in items:
            heapq.heappush(self._heap, (min(due, now_us), seq, sent, item))

    def next_due_us(self) -> int | None:
        """The link time at which the next datagram falls due [us], or None if nothing is in flight."""
        due = self._heap[0][0] if self._heap else None
        for st in (self._main, self._wall):
            if st.held is not None:
                h = st.held.due_us + REORDER_MAX_HOLD_US
                due = h if due is None else min(due, h)
        return due

    def pop_due(self, now_us: int) -> list[tuple[int, Any]]:
        """(due time [us], datagram) of every datagram due at ``now_us``, in delivery order."""
        for st in (self._main, self._wall):
            held = st.held
            if held is not None and now_us >= held.due_us + REORDER_MAX_HOLD_US:
                st.held = None  # nothing overtook it in time: out it goes
                self._enqueue(st, held.due_us + REORDER_MAX_HOLD_US, held.sent_us, held.item)
        heap = self._heap
        out: list[tuple[int, Any]] = []
        c = self.counters
        while heap and heap[0][0] <= now_us:
            due, _, sent, item = heapq.heappop(heap)
            c.delivered += 1
            d = now_us - sent
            if d > c.delay_max_us:
                c.delay_max_us = d
            out.append((due, item))
        return out

    def __len__(self) -> int:
        return len(self._heap) + (self._main.held is not None) + (self._wall.held is not None)


__all__ = [
    "MAX_DELAY_US",
    "REORDER_MAX_HOLD_US",
    "ImpairedQueue",
    "ImpairmentCounters",
    "ImpairmentError",
    "ImpairmentSpec",
    "LinkImpairment",
]


def parse_directions(text: str, what: str) -> tuple[float, float]:
    """``"V"`` (both directions) or ``"DOWN,UP"`` (vehicle->client, client->vehicle) as floats.

    Raises:
        ImpairmentError: not one or two finite numbers (the message names ``what``).
    """
    parts = [p.strip() for p in str(text).split(",")]
    if len(parts) not in (1, 2):
        raise ImpairmentError(f"{what}: expected VALUE or DOWN,UP, got {text!r}")
    try:
        vals = [float(p) for p in parts]
    except ValueError:
        raise ImpairmentError(f"{what}: expected VALUE or DOWN,UP, got {text!r}") from None
    if not all(math.isfinite(v) for v in vals):
        raise ImpairmentError(f"{what}: values must be finite, got {text!r}")
    return (vals[0], vals[-1])


def impairment_from_options(
    latency_ms: str | None = None,
    jitter_ms: str | None = None,
    loss: str | None = None,
    duplicate: str | None = None,
    reorder: str | None = None,
    seed: int = 0,
) -> LinkImpairment:
    """The :class:`LinkImpairment` of the command-line options (each ``VALUE`` or ``DOWN,UP``).

    Raises:
        ImpairmentError: a value out of range (the message names the option).
    """
    def pair(text: str | None, what: str) -> tuple[float, float]:
        return (0.0, 0.0) if text is None else parse_directions(text, what)

    lat = pair(latency_ms, "--link-latency-ms")
    jit = pair(jitter_ms, "--link-jitter-ms")
    los = pair(loss, "--link-loss")
    dup = pair(duplicate, "--link-duplicate")
    reo = pair(reorder, "--link-reorder")
    if not isinstance(seed, int) or seed < 0:
        raise ImpairmentError(f"--link-seed must be an integer >= 0, got {seed!r}")
    specs = []
    for k in (0, 1):
        for name, v, hi in (
            ("--link-latency-ms", lat[k], MAX_DELAY_US / 1000),
            ("--link-jitter-ms", jit[k], MAX_DELAY_US / 1000),
            ("--link-loss", los[k], 1.0),
            ("--link-duplicate", dup[k], 1.0),
            ("--link-reorder", reo[k], 1.0),
        ):
            if not 0.0 <= v <= hi:
                raise ImpairmentError(f"{name} must be in [0, {hi:g}], got {v:g}")
        specs.append(
            ImpairmentSpec(round(lat[k] * 1000), round(jit[k] * 1000), los[k], dup[k], reo[k])
        )
    return LinkImpairment(down=specs[0], up=specs[1], seed=seed)


__all__ += ["impairment_from_options", "parse_directions"]
