"""The recorder's fast MCAP message path: the one module that touches ``mcap`` internals.

``mcap``'s ``Writer.add_message`` costs two ``struct.pack`` calls, a list append and
statistics updates per message; the recorder's writer adds tens of thousands of messages a
second. :class:`MessageSink` buffers messages and moves them into the Writer's open chunk in
one pass. It reaches into the Writer's name-mangled state, which is not API, so:

* it runs only on the mcap versions it was checked against (:data:`FAST_MCAP_VERSIONS`,
  read from the installed distribution at run time), and only when that state has the
  expected shape;
* everywhere else it calls the public ``Writer.add_message``: the same file, more slowly;
* ``tests/test_recorder_roundtrip.py`` checks that both paths write byte-identical files.

Before adding a version to :data:`FAST_MCAP_VERSIONS`, run that test on it.
"""

from __future__ import annotations

import array
import struct
import sys
from functools import lru_cache
from importlib import metadata
from itertools import chain
from typing import Any

import numpy as np
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import Writer

#: ``major.minor`` releases of mcap whose Writer internals the fast path was checked against.
FAST_MCAP_VERSIONS = ("1.5", "1.6")


@lru_cache(maxsize=1)
def fast_path_supported() -> bool:
    """True when the installed mcap is one the fast path was checked against."""
    try:
        version = metadata.version("mcap")
    except metadata.PackageNotFoundError:
        return False
    return ".".join(version.split(".")[:2]) in FAST_MCAP_VERSIONS


_MESSAGE_RECORD = struct.Struct("<BQHIQQ")  # opcode, record length, channel, sequence, log, publish time
_MESSAGE_HEADER = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                            ("log_time", "<u8"), ("publish_time", "<u8")])  # the same, packed


class _PackedMessageIndex(MessageIndex):
    """A chunk's message index kept as packed little-endian (log time, offset) pairs: the
    ``mcap`` one keeps a list of tuples and writes two ``struct.pack`` calls per message."""

    def __init__(self, channel_id: int) -> None:
        super().__init__(channel_id=channel_id, records=[])
        self.packed = array.array("Q")

    def write(self, stream: Any) -> None:
        data = self.packed
        if sys.byteorder != "little":
            data = array.array("Q", data)
            data.byteswap()
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(data) * 8)
        stream.write(data.tobytes())
        stream.finish_record()


class MessageSink:
    """``Writer.add_message`` at a fraction of its cost (the writer's hot path).

    Messages are appended to a local buffer with their (log time, offset) index entries;
    :meth:`sync` moves them into the Writer's open chunk and updates its statistics, the
    chunk's message indexes and time range in one pass, exactly as ``add_message`` would
    have one message at a time (mcap 1.5-1.6). It must run before any other Writer call
    (the core does so). It reaches into the Writer's private state, so it is only used
    on an mcap version it was checked against (:data:`FAST_MCAP_VERSIONS`) whose state
    looks as expected; anywhere else it is ``Writer.add_message`` itself (same file,
    slower). A test checks that both produce byte-identical files.
    """

    def __init__(self, writer: Writer) -> None:
        self.writer = writer
        self.fast = False
        self.buf = bytearray()
        self.base = 0  # offset of ``buf`` in the open chunk
        self.pending: dict[int, array.array] = {}
        self.last_log_time: list[int] = []  # per channel id
        self.counts: list[int] = []  # messages per channel id (synced)
        self.first_ns: int | None = None  # earliest log time (synced)
        self.last_ns = 0  # latest log time (synced)
        self.dirty = False  # messages since the last flush
        # the vehicle clock (lockstep logs): log time = anchor + vehicle time of the latest
        # clock point; a message after it at most ``clock_span_ns`` later (-1: host clock)
        self.clock_host_ns = -1
        self.clock_log_ns = 0
        self.clock_span_ns = 0
        self.clock_anchor_ns: int | None = None
        if not fast_path_supported():
            return
        try:
            self.stats = writer._Writer__statistics  # type: ignore[attr-defined]
            self.chunk = writer._Writer__chunk_builder  # type: ignore[attr-defined]
            self.chunk_size = writer._Writer__chunk_size  # type: ignore[attr-defined]
            self.finalize = writer._Writer__maybe_finalize_chunk  # type: ignore[attr-defined]
            chunk = self.chunk
            self.fast = (
                chunk is not None
                and isinstance(chunk.message_indices, dict)
                and hasattr(chunk.record_writer, "_buffer")
                and hasattr(chunk, "num_messages")
                and hasattr(self.stats, "channel_message_counts")
            )
        except AttributeError:
            self.fast = False

    def channel(self, channel_id: int) -> None:
        """A channel was registered (ids count up from 1)."""
        grow = channel_id + 1 - len(self.counts)
        if grow > 0:
            self.counts += [0] * grow
            self.last_log_time += [0] * grow

    def put(self, channel_id: int, t_ns: int, data: bytes) -> None:
        """One message at host time ``t_ns`` (publish time). Its log time is the host time,
        or on the vehicle clock (:meth:`clock`) the latest clock point's log time plus the
        host time since, at most one control period; either way made non-decreasing per
        channel (a frame stamped a few microseconds before the previous one by another
        thread is logged at the previous time)."""
        log_time = t_ns
        if self.clock_host_ns >= 0:
            dt = t_ns - self.clock_host_ns
            log_time = self.clock_log_ns + (dt if dt < self.clock_span_ns else self.clock_span_ns)
        last = self.last_log_time[channel_id]
        if log_time >= last:
            self.last_log_time[channel_id] = log_time
        else:
            log_time = last
        self.add(channel_id, log_time, data, t_ns)

    def log_time_of(self, t_ns: int) -> int:
        """The log time a message at host time ``t_ns`` gets now (before the per-channel
        ordering): what the Foxglove messages' own ``timestamp`` fields carry."""
        if self.clock_host_ns < 0:
            return t_ns
        dt = t_ns - self.clock_host_ns
        return self.clock_log_ns + (dt if dt < self.clock_span_ns else self.clock_span_ns)

    def clock(self, host_ns: int, vehicle_ns: int) -> None:
        """A clock point: the vehicle's time ``vehicle_ns`` [ns since its boot] at host time
        ``host_ns``. The first one anchors the vehicle clock to the host's (log time =
        anchor + vehicle time, so the messages before it, on host time, lead up to it); a
        clock that goes back by more than a second (a reboot) is re-anchored to go on from
        where it was, smaller steps back (rounding of time_boot_ms) are held."""
        if self.clock_anchor_ns is None:
            self.clock_anchor_ns = host_ns - vehicle_ns
        log = self.clock_anchor_ns + vehicle_ns
        if log < self.clock_log_ns:
            if self.clock_log_ns - log > 1_000_000_000:
                self.clock_anchor_ns += self.clock_log_ns - log
            log = self.clock_log_ns
        self.clock_host_ns = host_ns
        self.clock_log_ns = log

    def add(self, channel_id: int, log_time: int, data: bytes, publish_time: int) -> None:
        """``Writer.add_message``, buffered."""
        if not self.fast:
            self.writer.add_message(channel_id, log_time, data, publish_time)
            self.counts[channel_id] += 1
            if self.first_ns is None or log_time < self.first_ns:
                self.first_ns = log_time
            if log_time > self.last_ns:
                self.last_ns = log_time
            self.dirty = True
            return
        buf = self.buf
        if not buf:
            self.base = self.chunk.record_writer._buffer.tell()
            self.dirty = True
        offset = self.base + len(buf)
        index = self.pending.get(channel_id)
        if index is None:
            index = self.pending[channel_id] = array.array("Q")
        index.append(log_time)
        index.append(offset)
        buf += _MESSAGE_RECORD.pack(Opcode.MESSAGE, 22 + len(data), channel_id, 0, log_time, publish_time)
        buf += data
        if offset + 31 + len(data) > self.chunk_size:
            self.sync()
            self.finalize()

    def add_batch(
        self, channel_ids: np.ndarray, log_times: np.ndarray, datas: list[bytes], publish_times: np.ndarray
    ) -> None:
        """:meth:`add` of each message in turn, the records' headers and index entries built
        with numpy a chunk at a time (a batch job's path: the same file as the loop)."""
        n = len(datas)
        if not self.fast:
            for message in zip(channel_ids.tolist(), log_times.tolist(), datas, publish_times.tolist(),
                               strict=True):
                self.add(*message)
            return
        record_sizes = np.fromiter(map(len, datas), dtype=np.int64, count=n) + _MESSAGE_RECORD.size
        cum = np.cumsum(record_sizes)  # the records' ends, from the batch's first
        start = 0
        while start < n:
            if not self.buf:
                self.base = self.chunk.record_writer._buffer.tell()
                self.dirty = True
            # fill + cum[j]: where message j ends in the open chunk
            fill = self.base + len(self.buf) - (int(cum[start - 1]) if start else 0)
            # add() closes the chunk after the first message that ends past its size
            closing = max(start, int(np.searchsorted(cum, self.chunk_size - fill, side="right")))
            stop = closing + 1 if closing < n else n
            offsets = fill + cum[start:stop] - record_sizes[start:stop]
            header = np.empty(stop - start, dtype=_MESSAGE_HEADER)
            header["opcode"] = Opcode.MESSAGE
            header["length"] = record_sizes[start:stop] - 9
            header["channel"] = channel_ids[start:stop]
            header["sequence"] = 0
            header["log_time"] = log_times[start:stop]
            header["publish_time"] = publish_times[start:stop]
            head = header.tobytes()
            size = _MESSAGE_RECORD.size
            heads = [head[k : k + size] for k in range(0, len(head), size)]
            self.buf += b"".join(chain.from_iterable(zip(heads, datas[start:stop], strict=True)))
            cids = channel_ids[start:stop]
            times = log_times[start:stop]
            present, first = np.unique(cids, return_index=True)
            for cid in present[np.argsort(first)].tolist():  # add()'s order of the index records
                sel = cids == cid
                pairs = np.empty((int(np.count_nonzero(sel)), 2), dtype=np.uint64)
                pairs[:, 0] = times[sel]
                pairs[:, 1] = offsets[sel]
                index = self.pending.get(cid)
                if index is None:
                    index = self.pending[cid] = array.array("Q")
                index.frombytes(pairs.tobytes())
            if closing < n:
                self.sync()
                self.finalize()
            start = stop

    def sync(self) -> None:
        """Move the buffered messages into the Writer's open chunk."""
        if not self.buf:
            return
        stats, chunk = self.stats, self.chunk
        chunk.record_writer._buffer.write(self.buf)
        indices = chunk.message_indices
        counts = stats.channel_message_counts
        own = self.counts
        total = 0
        lo = hi = None
        for channel_id, pending in self.pending.items():
            times = pending[0::2]
            n = len(times)
            total += n
            counts[channel_id] += n
            if channel_id < len(own):
                own[channel_id] += n
            t_min, t_max = min(times), max(times)
            lo = t_min if lo is None or t_min < lo else lo
            hi = t_max if hi is None or t_max > hi else hi
            index = indices.get(channel_id)
            if index is None:
                index = indices[channel_id] = _PackedMessageIndex(channel_id)
            index.packed.extend(pending)
        if stats.message_count == 0 or lo < stats.message_start_time:
            stats.message_start_time = lo
        if hi > stats.message_end_time:
            stats.message_end_time = hi
        stats.message_count += total
        if chunk.num_messages == 0 or lo < chunk.message_start_time:
            chunk.message_start_time = lo
        if hi > chunk.message_end_time:
            chunk.message_end_time = hi
        chunk.num_messages += total
        if self.first_ns is None or lo < self.first_ns:
            self.first_ns = lo
        if hi > self.last_ns:
            self.last_ns = hi
        self.buf = bytearray()
        self.pending = {}
