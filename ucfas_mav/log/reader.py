"""Reading the recorder's MCAP logs: messages, control steps, raw MAVLink frames, metadata.

:func:`open_log` opens a finished file with mcap's seeking reader (summary and chunk
indexes, chunk CRCs checked). A file without a valid footer (the recording process was
killed, the disk filled up, the copy was cut short) is read by the walker of
:mod:`ucfas_mav.log.scan`, which keeps every complete, intact chunk and stops at the
first incomplete record (the rules are in that module's doc); what was
lost is described in :attr:`LogFile.damage` (``ucfas-mav log recover`` writes a
finished copy). Every problem a user can meet (missing, empty, not MCAP, truncated,
corrupt) is a :class:`LogError` with a one-line message.
"""

from __future__ import annotations

import json
import struct
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
from mcap.reader import SeekingReader
from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.summary import Summary

from ucfas_mav.core.types import StepRecord
from ucfas_mav.log import schemas
from ucfas_mav.log.format import TOPIC_RAW, TOPIC_STEP, Direction, RunMetadata, step_from_dict
from ucfas_mav.log.scan import (
    CHUNK_ERRORS,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_METADATA,
    ChunkData,
    LogError,
    McapFile,
    ScanReport,
    chunk_columns,
    indexed_columns,
    message_index,
)


@dataclass(frozen=True)
class ChannelInfo:
    """One channel (topic) of a log.

    Attributes:
        id: MCAP channel id.
        topic: topic name.
        message_encoding: ``json`` for every channel this project writes.
        schema_name, schema_encoding: the channel's schema (``""`` when it has none).
        schema_data: the schema text (bytes).
        message_count: messages on the channel.
    """

    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_count: int


@dataclass(frozen=True)
class LogMessage:
    """One message. Times are host wall times [ns since epoch]: ``log_time_ns`` as indexed
    (non-decreasing per channel), ``publish_time_ns`` exactly as the caller stamped it."""

    topic: str
    channel_id: int
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes

    def json(self) -> Any:
        """The message decoded from JSON (non-finite floats stay strings: see ucfas_mav.log.schemas)."""
        return json.loads(self.data)


@dataclass(frozen=True)
class RawFrame:
    """One recorded MAVLink frame.

    Attributes:
        direction: RX (received by the recording host) or TX (sent by it).
        host_time_ns: host time of the send/receive [ns since epoch] (the MCAP publish time).
        raw: the frame, byte-exact.
        msgid, name, sysid, compid, seq: its header (name ``""`` if unknown to the dialect).
        log_time_ns: its MCAP log time [ns]: the host time, or in a lockstep log the vehicle's
            clock anchored to the host's (:data:`ucfas_mav.log.format.CLOCK_METADATA`); the
            flight's own pace either way.
    """

    direction: Direction
    host_time_ns: int
    raw: bytes
    msgid: int
    name: str
    sysid: int
    compid: int
    seq: int
    log_time_ns: int = 0


@dataclass(frozen=True)
class DecodedMessage:
    """One message of a ``/mavlink/{rx,tx}/<NAME>`` topic.

    ``fields`` are the JSON fields (with ``_sysid``, ``_compid``, ``_seq``); non-finite
    floats are the strings ``"NaN"``, ``"Infinity"``, ``"-Infinity"``.
    """

    direction: Direction
    name: str
    host_time_ns: int
    fields: dict[str, Any]


@dataclass
class StepArrays:
    """All ``/ucfas/step`` records of a log as numpy arrays (N steps; vectors are (N, 3)).

    Attributes:
        step: step counter. phase: flight phase names (str array).
        log_time_ns: host time of each step [ns] (setpoint sent).
        time_s: vehicle time of the state [s].
        position_ned_m, velocity_ned_mps, euler_rad, rates_frd_radps: state.
        reference_time_s, reference_position_ned_m, reference_velocity_ned_mps,
        reference_acceleration_ned_mps2, reference_jerk_ned_mps3, reference_snap_ned_mps4,
        reference_yaw_rad, reference_yaw_rate_radps, reference_yaw_accel_radps2: reference.
        thrust_n [N], torque_frd_nm [N m]: command. limits: ``Limit`` bit sets.
        error_position_ned_m [m], error_yaw_rad [rad]: state minus reference (yaw wrapped).
        state_received_ns, setpoint_sent_ns [ns]; latency_s, compute_s, state_age_s [s].
        diagnostics: numeric diagnostics by name ((N,) or (N, k) float; NaN where a step
            has none).
    """

    step: np.ndarray
    phase: np.ndarray
    log_time_ns: np.ndarray
    time_s: np.ndarray
    position_ned_m: np.ndarray
    velocity_ned_mps: np.ndarray
    euler_rad: np.ndarray
    rates_frd_radps: np.ndarray
    reference_time_s: np.ndarray
    reference_position_ned_m: np.ndarray
    reference_velocity_ned_mps: np.ndarray
    reference_acceleration_ned_mps2: np.ndarray
    reference_jerk_ned_mps3: np.ndarray
    reference_snap_ned_mps4: np.ndarray
    reference_yaw_rad: np.ndarray
    reference_yaw_rate_radps: np.ndarray
    reference_yaw_accel_radps2: np.ndarray
    thrust_n: np.ndarray
    torque_frd_nm: np.ndarray
    limits: np.ndarray
    error_position_ned_m: np.ndarray
    error_yaw_rad: np.ndarray
    state_received_ns: np.ndarray
    setpoint_sent_ns: np.ndarray
    latency_s: np.ndarray
    compute_s: np.ndarray
    state_age_s: np.ndarray
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.step.shape[0])


# --- the columnar scan -----------------------------------------------------------------------


class TopicScan:
    """One pass over an MCAP file, keeping the messages of wanted topics chunk by chunk
    (the fast columnar path analysis reads logs through; use :func:`scan_topics`).

    ``sink(topic, publish_times, datas)`` is called once per chunk (and at the end for
    messages outside chunks) per wanted topic that had messages, with the messages' bytes
    in file order; ``publish_times`` [ns] (the host's send/receive times) is None unless
    ``wants_times(topic)``. Only wanted channels are touched, through each chunk's Message
    Index records when they are intact (record by record otherwise). The file is walked
    by :class:`ucfas_mav.log.scan.McapFile` (its damaged-file rules); the walk reads up to
    the data section's end (DataEnd), and a corrupt record raises :class:`LogError`.

    Attributes (after :meth:`run`):
        topics: topic of every channel id seen.
        metadata: every metadata record by name (records of one name merged in file order).
        messages: messages in the file (every topic). counts: the same per channel id.
        start_ns, end_ns: first and last message log time [ns] (None without messages).
        finished: the data section ended (DataEnd record reached).
        truncated: the file ends inside a record.
        corrupt_chunks: chunks that failed to decompress, their CRC or their record walk.
    """

    def __init__(
        self,
        wanted: Callable[[str], bool],
        wants_times: Callable[[str], bool],
        sink: Callable[[str, list[int] | None, list[bytes]], None],
    ) -> None:
        self.wanted = wanted
        self.wants_times = wants_times
        self.sink = sink
        self.topics: dict[int, str] = {}
        self._keep: dict[int, bool] = {}
        self._counts = [0] * 65536
        self.metadata: dict[str, dict[str, str]] = {}
        self.messages = 0
        self.truncated = False
        self.finished = False
        self.corrupt_chunks = 0
        self.start_ns: int | None = None
        self.end_ns: int | None = None
        # messages of channels whose Channel record has not been seen yet: cid -> (times, datas)
        self._orphans: dict[int, tuple[list[int], list[bytes]]] = {}
        # messages outside chunks: cid -> (times, datas)
        self._loose: dict[int, tuple[list[int], list[bytes]]] = {}
        # the last chunk read, waiting for its Message Index records (None in the index
        # once one of them is malformed: the chunk is then read record by record)
        self._open: ChunkData | None = None
        self._index: dict[int, np.ndarray] | None = None

    @property
    def counts(self) -> dict[int, int]:
        """Messages per channel id."""
        return {cid: n for cid, n in enumerate(self._counts) if n}

    def _channel(self, cid: int, topic: str) -> None:
        self.topics[cid] = topic
        self._keep[cid] = self.wanted(topic)

    def _span(self, t0: int, t1: int) -> None:
        self.start_ns = t0 if self.start_ns is None else min(self.start_ns, t0)
        self.end_ns = t1 if self.end_ns is None else max(self.end_ns, t1)

    def _message_index(self, mcap: McapFile, body: int, end: int) -> None:
        if self._open is None or self._index is None:
            return
        try:
            cid, entries = message_index(mcap.buf, body, end)
        except (ValueError, struct.error):
            self._index = None
            return
        self._index[cid] = entries

    def _finish_chunk(self, mcap: McapFile, trust_index: bool = True) -> None:
        """Take the messages of the open chunk: through its Message Index records when every
        channel in it is known (only wanted channels are touched), else record by record."""
        chunk, index = self._open, self._index
        if chunk is None:
            return
        self._open = self._index = None
        got = None
        if trust_index and index and all(cid in self._keep for cid in index):
            try:
                n_msg, got = self._indexed_records(chunk.data, index)
            except CHUNK_ERRORS:
                got = None
        try:
            if got is None:
                n_msg, counts, got = chunk_columns(chunk.data, self._keep, self._channel)
                for cid, n in counts.items():
                    self._counts[cid] += n
        except CHUNK_ERRORS:
            mcap.report.corrupt_chunks += 1
            return
        if n_msg:
            self.messages += n_msg
            self._span(chunk.start_ns, chunk.end_ns)
        self._deliver(got)

    def _indexed_records(
        self, data: bytes, index: dict[int, np.ndarray]
    ) -> tuple[int, dict[int, tuple[list[int], list[bytes]]]]:
        got: dict[int, tuple[list[int], list[bytes]]] = {}
        n_msg = 0
        for cid, entries in index.items():
            n_msg += len(entries)
            if self._keep[cid] and len(entries):
                got[cid] = indexed_columns(data, cid, entries, self.wants_times(self.topics[cid]))
        for cid, entries in index.items():  # counted only once the whole chunk is taken
            self._counts[cid] += len(entries)
        return n_msg, got

    def _deliver(self, got: dict[int, tuple[list[int], list[bytes]]]) -> None:
        for cid, (times, datas) in got.items():
            k = self._keep.get(cid)
            if k is None:  # Channel record not seen yet (it may be in the summary section)
                old = self._orphans.setdefault(cid, ([], []))
                old[0].extend(times)
                old[1].extend(datas)
            elif k:
                topic = self.topics[cid]
                self.sink(topic, times if self.wants_times(topic) else None, datas)

    def _top_message(self, message: Message) -> None:
        cid = message.channel_id
        self._counts[cid] += 1
        self.messages += 1
        self._span(message.log_time, message.log_time)
        if self._keep.get(cid) is not False:
            entry = self._loose.setdefault(cid, ([], []))
            entry[0].append(message.publish_time)
            entry[1].append(message.data)

    def run(self, path: Path, progress: Callable[[float, int], None] | None = None) -> None:
        """Scan the file; raises :class:`LogError` for a file that is not MCAP or corrupt."""
        with McapFile(path) as mcap:
            self._walk(mcap, progress)
            report = mcap.report
        self.truncated = report.truncated and not self.finished  # a cut summary loses no data
        self.corrupt_chunks = report.corrupt_chunks
        if report.corrupt and not self.finished:
            raise LogError(f"{path}: corrupt MCAP ({report.stop_reason})")
        if self._loose:
            self._deliver(self._loose)
        if self._orphans:
            orphans, self._orphans = self._orphans, {}
            self._deliver(orphans)  # still unknown channels are dropped
        if progress is not None:
            progress(1.0, self.messages)

    def _walk(self, mcap: McapFile, progress: Callable[[float, int], None] | None) -> None:
        size = mcap.size
        last = 0.0
        for op, body, end in mcap.records():
            if self.finished:  # the summary section, read for channels whose messages came first
                if op == OP_CHANNEL:
                    channel = mcap.parse(op, body, end)
                    if not isinstance(channel, Channel):
                        break
                    self._channel(channel.id, channel.topic)
                continue
            if op == OP_MESSAGE_INDEX:
                self._message_index(mcap, body, end)
                continue
            self._finish_chunk(mcap)
            if op == OP_CHUNK:
                self._open = mcap.chunk(body, end)
                self._index = {}
            elif op in (OP_MESSAGE, OP_CHANNEL, OP_METADATA):
                record = mcap.parse(op, body, end)
                if record is None:
                    break
                if isinstance(record, Message):
                    self._top_message(record)
                elif isinstance(record, Channel):
                    self._channel(record.id, record.topic)
                elif isinstance(record, Metadata):  # several records of a name merge in file order
                    self.metadata.setdefault(record.name, {}).update(record.metadata)
            elif op == OP_DATA_END:
                self.finished = True
                if not self._orphans:  # else the summary section may hold their Channel records
                    break
            if progress is not None:
                now = time.monotonic()
                if now - last > 0.1:
                    last = now
                    progress(end / size, self.messages)
        # a cut may have left the last chunk's index incomplete: read that chunk itself
        self._finish_chunk(mcap, trust_index=not mcap.report.truncated)


def scan_topics(
    path: str | Path,
    wanted: Callable[[str], bool],
    sink: Callable[[str, list[int] | None, list[bytes]], None],
    *,
    wants_times: Callable[[str], bool] | None = None,
    progress: Callable[[float, int], None] | None = None,
) -> TopicScan:
    """Scan ``path`` once, handing the messages of wanted topics to ``sink`` chunk by chunk
    (see :class:`TopicScan`); ``progress(fraction of the file read, messages so far)`` is
    called now and then.

    Raises:
        LogError: missing, not a regular file, empty, not MCAP, or unreadable.
    """
    p = Path(path)
    scan = TopicScan(wanted, wants_times or (lambda _topic: False), sink)
    try:
        scan.run(p, progress)
    except OSError as exc:
        raise LogError(f"{p}: cannot read: {exc.strerror or exc}") from exc
    except ValueError as exc:
        raise LogError(f"{p}: unreadable: {exc}") from exc
    return scan


# --- the log file -------------------------------------------------------------------


class LogFile:
    """An opened log. Use :func:`open_log`.

    Attributes:
        path: the file.
        finished: the file has a valid footer and summary (read with the seeking reader).
        damage: what could not be read ("" for an intact finished file).
        scan: the streaming scan's report (None for a finished file read by the seeking reader).
        metadata: every metadata record by name (``run``, ``summary``, ...).
        run: the ``run`` metadata as :class:`RunMetadata`, or None.
        attachments: (name, media type, data) of every attachment.
        channels: the channels, in id order.
    """

    def __init__(self, path: Path, *, allow_unfinished: bool = True) -> None:
        self.path = path
        self.scan: ScanReport | None = None
        self.damage = ""
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: list[tuple[str, str, bytes]] = []
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._counts: dict[int, int] = {}
        self._start_ns = 0
        self._end_ns = 0
        self._file: BinaryIO | None = None
        self._reader: SeekingReader | None = None

        with McapFile(path) as mcap:  # LogError for missing, empty, not MCAP
            reason = mcap.footer_problem()
        if not reason:
            try:
                self._open_seeking()
            except LogError:
                raise
            except Exception as exc:  # a corrupt summary: fall back to the scan
                self._close_file()
                reason = f"unreadable summary ({type(exc).__name__}: {exc})"
        self.finished = not reason
        if reason:
            self._open_scanning()
            if self.scan is not None and self.scan.footer and not self.scan.corrupt_chunks:
                self.damage = reason  # intact data, broken summary
            else:
                self.damage = self.scan.describe() if self.scan else reason
            if not allow_unfinished:
                raise LogError(
                    f"{path}: truncated or unfinished MCAP ({self.damage}); "
                    f"'ucfas-mav log recover {path}' writes a readable copy"
                )
        run = self.metadata.get("run")
        config_toml = next(
            (data.decode(errors="replace") for n, _m, data in self.attachments if n == "config.toml"), None
        )
        self.run = RunMetadata.from_record(run, config_toml) if run is not None else None

    # --- opening ------------------------------------------------------------------

    def _open_seeking(self) -> None:
        self._file = open(self.path, "rb")  # noqa: SIM115 - closed by close()
        reader = SeekingReader(self._file, validate_crcs=True)
        summary = reader.get_summary()
        if summary is None:
            raise ValueError("the footer has no summary section")
        if not summary.chunk_indexes and summary.statistics and summary.statistics.message_count:
            raise ValueError("the summary has no chunk index")
        self._reader = reader
        self._schemas = dict(summary.schemas)
        self._channels = dict(summary.channels)
        stats = summary.statistics
        if stats is not None:
            self._counts = dict(stats.channel_message_counts)
            self._start_ns = stats.message_start_time
            self._end_ns = stats.message_end_time
        for record in reader.iter_metadata():  # several records of a name merge in file order
            self.metadata.setdefault(record.name, {}).update(record.metadata)
        for record in reader.iter_attachments():
            self.attachments.append((record.name, record.media_type, bytes(record.data)))

    def _open_scanning(self) -> None:
        counts: dict[int, int] = {}
        start = end = None
        with McapFile(self.path) as mcap:
            for record in mcap.parsed():
                if isinstance(record, Message):
                    counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                    t = record.log_time
                    if start is None or t < start:
                        start = t
                    if end is None or t > end:
                        end = t
                elif isinstance(record, Schema):
                    self._schemas[record.id] = record
                elif isinstance(record, Channel):
                    self._channels[record.id] = record
                elif isinstance(record, Metadata):  # several records of a name merge in file order
                    self.metadata.setdefault(record.name, {}).update(record.metadata)
                elif isinstance(record, Attachment):
                    self.attachments.append((record.name, record.media_type, bytes(record.data)))
            self.scan = mcap.report
        self._counts = counts
        self._start_ns = start or 0
        self._end_ns = end or 0

    # --- queries ------------------------------------------------------------------

    @property
    def channels(self) -> list[ChannelInfo]:
        out = []
        for cid, ch in sorted(self._channels.items()):
            schema = self._schemas.get(ch.schema_id)
            out.append(
                ChannelInfo(
                    id=cid,
                    topic=ch.topic,
                    message_encoding=ch.message_encoding,
                    schema_name=schema.name if schema else "",
                    schema_encoding=schema.encoding if schema else "",
                    schema_data=bytes(schema.data) if schema else b"",
                    message_count=self._counts.get(cid, 0),
                )
            )
        return out

    @property
    def summary(self) -> Summary | None:
        """The MCAP summary section of a finished file (None for a scanned one)."""
        return self._reader.get_summary() if self._reader is not None else None

    @property
    def topics(self) -> list[str]:
        return [c.topic for c in self.channels]

    @property
    def message_count(self) -> int:
        return sum(self._counts.values())

    @property
    def start_time_ns(self) -> int:
        """First message log time [ns] (0 if no messages)."""
        return self._start_ns

    @property
    def end_time_ns(self) -> int:
        """Last message log time [ns] (0 if no messages)."""
        return self._end_ns

    def iter_messages(self, topics: Iterable[str] | str | None = None) -> Iterator[LogMessage]:
        """Messages in file order (write order: log time is non-decreasing per channel).

        Raises:
            LogError: a chunk is corrupt (finished files; an unfinished file's corrupt
                chunks were skipped and counted in :attr:`damage`).
        """
        if isinstance(topics, str):
            topics = [topics]
        wanted = None if topics is None else set(topics)
        if self._reader is not None:
            yield from self._iter_seeking(wanted)
            return
        ids = None if wanted is None else {cid for cid, ch in self._channels.items() if ch.topic in wanted}
        channels = self._channels
        with McapFile(self.path) as mcap:
            for record in mcap.parsed():
                if isinstance(record, Message):
                    if ids is not None and record.channel_id not in ids:
                        continue
                    channel = channels.get(record.channel_id)
                    if channel is None:
                        continue
                    yield LogMessage(
                        channel.topic,
                        record.channel_id,
                        record.log_time,
                        record.publish_time,
                        record.sequence,
                        record.data,
                    )
                elif isinstance(record, Channel):
                    channels.setdefault(record.id, record)

    def _iter_seeking(self, wanted: set[str] | None) -> Iterator[LogMessage]:
        assert self._reader is not None
        try:
            for _schema, channel, message in self._reader.iter_messages(
                topics=None if wanted is None else sorted(wanted), log_time_order=False
            ):
                yield LogMessage(
                    channel.topic,
                    channel.id,
                    message.log_time,
                    message.publish_time,
                    message.sequence,
                    message.data,
                )
        except LogError:
            raise
        except Exception as exc:
            raise LogError(f"{self.path}: corrupt data ({type(exc).__name__}: {exc})") from None

    def iter_steps(self) -> Iterator[StepRecord]:
        """Every ``/ucfas/step`` record, in order.

        Raises:
            LogError: a step message is malformed, or a chunk is corrupt.
        """
        for message in self.iter_messages(TOPIC_STEP):
            try:
                yield step_from_dict(message.json())
            except (KeyError, ValueError, TypeError) as exc:
                raise LogError(
                    f"{self.path}: malformed step record at {message.log_time_ns} ns: {exc}"
                ) from None

    def steps_arrays(self) -> StepArrays:
        """Every step as numpy arrays (see :class:`StepArrays`)."""
        rows = []
        for message in self.iter_messages(TOPIC_STEP):
            try:
                rows.append((message.log_time_ns, message.json()))
            except ValueError as exc:
                raise LogError(f"{self.path}: malformed step record: {exc}") from None
        try:
            return _steps_arrays(rows)
        except (KeyError, ValueError, TypeError) as exc:
            raise LogError(f"{self.path}: malformed step record: {exc}") from None

    def iter_frames(self, direction: Direction | None = None) -> Iterator[RawFrame]:
        """Every raw MAVLink frame (``/mavlink/raw``) in order, optionally of one direction."""
        import base64

        want = None if direction is None else direction.value
        for message in self.iter_messages(TOPIC_RAW):
            try:
                d = message.json()
                if want is not None and d["dir"] != want:
                    continue
                yield RawFrame(
                    direction=Direction(d["dir"]),
                    host_time_ns=message.publish_time_ns,
                    raw=base64.b64decode(d["frame_b64"], validate=True),
                    msgid=int(d["msgid"]),
                    name=str(d["name"]),
                    sysid=int(d["sysid"]),
                    compid=int(d["compid"]),
                    seq=int(d["seq"]),
                    log_time_ns=message.log_time_ns,
                )
            except (KeyError, ValueError, TypeError) as exc:
                raise LogError(
                    f"{self.path}: malformed raw frame at {message.log_time_ns} ns: {exc}"
                ) from None

    def iter_decoded(
        self, direction: Direction | None = None, names: Iterable[str] | None = None
    ) -> Iterator[DecodedMessage]:
        """Messages of the decoded topics ``/mavlink/{rx,tx}/<NAME>``, in order."""
        dirs = ("rx", "tx") if direction is None else (direction.value,)
        name_set = None if names is None else set(names)
        topics = []
        for topic in self.topics:
            parts = topic.split("/")
            if (
                len(parts) == 4
                and parts[1] == "mavlink"
                and parts[2] in dirs
                and (name_set is None or parts[3] in name_set)
            ):
                topics.append(topic)
        if not topics:
            return
        for message in self.iter_messages(topics):
            _, _, d, name = message.topic.split("/")
            yield DecodedMessage(Direction(d), name, message.publish_time_ns, message.json())

    def close(self) -> None:
        self._close_file()

    def _close_file(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None
        self._reader = None

    def __enter__(self) -> LogFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_log(path: str | Path, *, allow_unfinished: bool = True) -> LogFile:
    """Open a log for reading.

    Args:
        path: the MCAP file.
        allow_unfinished: read a file without a valid footer by the streaming scan
            (complete chunks only) instead of raising.

    Raises:
        LogError: missing, empty, not MCAP, or (``allow_unfinished=False``) unfinished.
    """
    return LogFile(Path(path), allow_unfinished=allow_unfinished)


# --- step arrays --------------------------------------------------------------------

_VEC_STATE = ("position_ned_m", "velocity_ned_mps", "euler_rad", "rates_frd_radps")
_VEC_REF = (
    "position_ned_m",
    "velocity_ned_mps",
    "acceleration_ned_mps2",
    "jerk_ned_mps3",
    "snap_ned_mps4",
)
_SCALAR_REF = ("time_s", "yaw_rad", "yaw_rate_radps", "yaw_accel_radps2")


def _num(value: Any) -> float:
    return schemas.decode_float(value) if value is not None else np.nan


def _vec(values: Any) -> list[float]:
    return [_num(v) for v in values]


def _steps_arrays(rows: list[tuple[int, dict[str, Any]]]) -> StepArrays:
    n = len(rows)
    f8 = np.float64

    def scalars(get: Any) -> np.ndarray:
        return np.array([_num(get(d)) for _, d in rows], dtype=f8) if n else np.zeros(0)

    def vectors(get: Any) -> np.ndarray:
        return np.array([_vec(get(d)) for _, d in rows], dtype=f8).reshape(n, 3)

    def ints(get: Any) -> np.ndarray:
        return np.array([int(get(d)) for _, d in rows], dtype=np.int64)

    diagnostics: dict[str, np.ndarray] = {}
    keys: dict[str, int] = {}
    for _, d in rows:
        diag = d.get("diagnostics")
        if isinstance(diag, dict):
            for key, value in diag.items():
                if key in keys:
                    continue
                if isinstance(value, (int, float)) and not isinstance(value, bool):
                    keys[key] = 0
                elif (
                    isinstance(value, list)
                    and value
                    and all(isinstance(v, (int, float, str)) and not isinstance(v, bool) for v in value)
                ):
                    keys[key] = len(value)
    for key, width in keys.items():
        shape = (n,) if width == 0 else (n, width)
        arr = np.full(shape, np.nan)
        for i, (_, d) in enumerate(rows):
            diag = d.get("diagnostics")
            if not isinstance(diag, dict) or key not in diag:
                continue
            value = diag[key]
            try:
                if width == 0:
                    arr[i] = _num(value)
                elif isinstance(value, list) and len(value) == width:
                    arr[i] = _vec(value)
            except (ValueError, TypeError):
                continue
        diagnostics[key] = arr

    return StepArrays(
        step=ints(lambda d: d["step"]),
        phase=np.array([str(d["phase"]) for _, d in rows], dtype=str),
        log_time_ns=np.array([t for t, _ in rows], dtype=np.int64),
        time_s=scalars(lambda d: d["state"]["time_s"]),
        **{k: vectors(lambda d, k=k: d["state"][k]) for k in _VEC_STATE},
        **{f"reference_{k}": vectors(lambda d, k=k: d["reference"][k]) for k in _VEC_REF},
        **{f"reference_{k}": scalars(lambda d, k=k: d["reference"][k]) for k in _SCALAR_REF},
        thrust_n=scalars(lambda d: d["command"]["thrust_n"]),
        torque_frd_nm=vectors(lambda d: d["command"]["torque_frd_nm"]),
        limits=ints(lambda d: d["limits"]),
        error_position_ned_m=vectors(lambda d: d["error"]["position_ned_m"]),
        error_yaw_rad=scalars(lambda d: d["error"]["yaw_rad"]),
        state_received_ns=ints(lambda d: d["timing"]["state_received_ns"]),
        setpoint_sent_ns=ints(lambda d: d["timing"]["setpoint_sent_ns"]),
        latency_s=scalars(lambda d: d["timing"]["latency_s"]),
        compute_s=scalars(lambda d: d["timing"]["compute_s"]),
        state_age_s=scalars(lambda d: d["timing"]["state_age_s"]),
        diagnostics=diagnostics,
    )
