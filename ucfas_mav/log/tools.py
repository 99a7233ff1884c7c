"""Log tools behind ``ucfas-mav log``: info, validate, recover, export (CSV, .tlog).

* :func:`log_info`: topics, message counts, rates, duration, gaps, MAVLink message
  types per direction, the run metadata.
* :func:`validate_log`: structural checks (footer, summary, chunk and message indexes,
  statistics agree with the data, a ``jsonschema`` schema on every channel, JSON on every
  message, non-decreasing log time per channel), every raw frame re-parsed by pymavlink
  (CRC checked), every decoded message equal to its raw frame re-decoded, every step
  record readable.
* :func:`recover_log`: a finished, readable copy of a truncated, killed or partly
  corrupt file (every complete, intact chunk), with a report of what was lost.
* :func:`export_csv`: one CSV per decoded message type and direction, and
  ``ucfas_step.csv`` with the step records' flattened columns.
* :func:`export_tlog`: the raw frames as a MAVLink telemetry log (``.tlog``: for each
  frame an 8-byte big-endian host time in microseconds, then the frame), for
  MAVExplorer, mavlogdump and QGroundControl.
"""

from __future__ import annotations

import base64
import csv
import errno
import json
import os
import struct
from collections import defaultdict, deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.records import Attachment, Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from ucfas_mav.log import schemas
from ucfas_mav.log.format import (
    OTHER_SYSTEM_PREFIX,
    PROFILE,
    TOPIC_RAW,
    TOPIC_STEP,
    Direction,
    step_from_dict,
)
from ucfas_mav.log.reader import LogError, LogFile, open_log
from ucfas_mav.log.scan import (
    MAX_CHUNK_BYTES,
    OP_CHUNK,
    OP_MESSAGE_INDEX,
    McapFile,
    ScanReport,
    message_entries,
    message_index,
)
from ucfas_mav.mavlink import codec

# --- info ---------------------------------------------------------------------------


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a log.

    Attributes:
        topic, schema_name: the channel.
        count: messages.
        first_ns, last_ns: first and last log time [ns].
        rate_hz: mean rate [Hz] ((count - 1) / span; 0 for fewer than 2 messages).
        max_gap_s: longest interval between consecutive messages [s].
    """

    topic: str
    schema_name: str
    count: int
    first_ns: int
    last_ns: int
    rate_hz: float
    max_gap_s: float


@dataclass(frozen=True)
class Gap:
    """An interval with no message at all on the MAVLink link (``/mavlink/raw``) [ns]."""

    start_ns: int
    end_ns: int

    @property
    def duration_s(self) -> float:
        return (self.end_ns - self.start_ns) * 1e-9


@dataclass(frozen=True)
class LogInfo:
    """Summary of a log (see :func:`log_info`)."""

    path: Path
    size_bytes: int
    finished: bool
    damage: str
    message_count: int
    start_ns: int
    end_ns: int
    topics: tuple[TopicInfo, ...]
    message_types: dict[str, dict[str, int]]
    gaps: tuple[Gap, ...]
    gap_threshold_s: float
    metadata: dict[str, dict[str, str]]
    attachments: tuple[str, ...]

    @property
    def duration_s(self) -> float:
        return max(0, self.end_ns - self.start_ns) * 1e-9

    def to_json(self) -> dict[str, Any]:
        """Plain JSON form (``ucfas-mav log info --json``)."""
        return {
            "path": str(self.path),
            "size_bytes": self.size_bytes,
            "finished": self.finished,
            "damage": self.damage,
            "message_count": self.message_count,
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": self.duration_s,
            "topics": [t.__dict__ for t in self.topics],
            "message_types": self.message_types,
            "gaps": [
                {"start_ns": g.start_ns, "end_ns": g.end_ns, "duration_s": g.duration_s} for g in self.gaps
            ],
            "gap_threshold_s": self.gap_threshold_s,
            "metadata": self.metadata,
            "attachments": list(self.attachments),
        }


def log_info(log: LogFile, *, gap_threshold_s: float = 0.5) -> LogInfo:
    """Topics, counts, rates, duration, gaps longer than ``gap_threshold_s`` on the link,
    MAVLink message types per direction, metadata (reads every message once)."""
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    counts: dict[str, int] = defaultdict(int)
    max_gap: dict[str, int] = defaultdict(int)
    link_gaps: list[Gap] = []
    threshold_ns = int(gap_threshold_s * 1e9)
    types: dict[str, dict[str, int]] = {"rx": defaultdict(int), "tx": defaultdict(int)}
    for message in log.iter_messages():
        topic = message.topic
        t = message.log_time_ns
        prev = last.get(topic)
        if prev is None:
            first[topic] = t
        else:
            gap = t - prev
            if gap > max_gap[topic]:
                max_gap[topic] = gap
            if topic == TOPIC_RAW and gap > threshold_ns:
                link_gaps.append(Gap(prev, t))
        last[topic] = t
        counts[topic] += 1
        parts = topic.split("/")
        if len(parts) == 4 and parts[1] == "mavlink" and parts[2] in types:
            types[parts[2]][parts[3]] += 1
    topics = []
    for ch in log.channels:
        n = counts.get(ch.topic, 0)
        f, la = first.get(ch.topic, 0), last.get(ch.topic, 0)
        span = (la - f) * 1e-9
        topics.append(
            TopicInfo(
                topic=ch.topic,
                schema_name=ch.schema_name,
                count=n,
                first_ns=f,
                last_ns=la,
                rate_hz=(n - 1) / span if n > 1 and span > 0 else 0.0,
                max_gap_s=max_gap.get(ch.topic, 0) * 1e-9,
            )
        )
    all_first = min(first.values()) if first else 0
    all_last = max(last.values()) if last else 0
    return LogInfo(
        path=log.path,
        size_bytes=log.path.stat().st_size,
        finished=log.finished,
        damage=log.damage,
        message_count=sum(counts.values()),
        start_ns=all_first,
        end_ns=all_last,
        topics=tuple(topics),
        message_types={d: dict(sorted(v.items())) for d, v in types.items()},
        gaps=tuple(link_gaps),
        gap_threshold_s=gap_threshold_s,
        metadata=log.metadata,
        attachments=tuple(name for name, _m, _d in log.attachments),
    )


def format_info(info: LogInfo) -> str:
    """Human-readable form of :func:`log_info`."""
    lines = [
        f"file:      {info.path} ({info.size_bytes} bytes, "
        f"{'finished' if info.finished else 'NOT finished'})",
    ]
    if info.damage:
        lines.append(f"damage:    {info.damage}")
    lines.append(f"messages:  {info.message_count} over {info.duration_s:.3f} s on {len(info.topics)} topics")
    run = info.metadata.get("run")
    if run:
        keys = ("vehicle", "side", "connection", "autopilot", "output_mode", "rate_hz", "seed")
        lines.append("run:       " + ", ".join(f"{k}={run[k]}" for k in keys if run.get(k)))
        if run.get("outcome") or run.get("exit_code"):
            code = f" (exit {run['exit_code']})" if run.get("exit_code") else ""
            lines.append(f"outcome:   {run.get('outcome') or '-'}{code}")
        try:
            versions = json.loads(run.get("versions", "{}")) or {}
            lines.append("versions:  " + ", ".join(f"{k} {v}" for k, v in versions.items()))
        except ValueError:
            pass
        if run.get("controller_config", "null") != "null":
            lines.append(f"controller: {run.get('controller_class') or 'recorded config'}")
        if run.get("trajectory", "null") != "null":
            lines.append(f"trajectory: {run['trajectory']}")
    summary = info.metadata.get("summary")
    if summary:
        lines.append(
            f"recorder:  {summary.get('total_messages', '?')} written, "
            f"{summary.get('dropped', '?')} dropped, "
            f"{summary.get('undecodable_frames', '?')} undecodable frames"
        )
    if info.attachments:
        lines.append("attachments: " + ", ".join(info.attachments))
    width = max((len(t.topic) for t in info.topics), default=10)
    lines.append("")
    lines.append(f"{'topic'.ljust(width)}  {'count':>8}  {'rate Hz':>9}  {'max gap s':>9}  schema")
    for t in info.topics:
        lines.append(
            f"{t.topic.ljust(width)}  {t.count:8d}  {t.rate_hz:9.2f}  {t.max_gap_s:9.3f}  {t.schema_name}"
        )
    for direction in ("rx", "tx"):
        names = info.message_types.get(direction) or {}
        if names:
            lines.append(f"{direction} types: " + ", ".join(f"{n} {c}" for n, c in names.items()))
    if info.gaps:
        lines.append(f"link gaps > {info.gap_threshold_s} s: {len(info.gaps)}")
        for g in info.gaps[:10]:
            offset = (g.start_ns - info.start_ns) * 1e-9
            lines.append(f"  at +{offset:.3f} s: {g.duration_s:.3f} s")
    else:
        lines.append(f"link gaps > {info.gap_threshold_s} s: none")
    return "\n".join(lines)


# --- validate -----------------------------------------------------------------------


@dataclass
class ValidationReport:
    """Outcome of :func:`validate_log`: ``problems`` empty means valid.

    ``checked`` counts what was checked (messages, frames, decoded, steps, channels).
    Only the first ``max_problems`` problems are listed; ``problem_count`` has them all.
    """

    path: Path
    problems: list[str] = field(default_factory=list)
    problem_count: int = 0
    checked: dict[str, int] = field(default_factory=dict)
    max_problems: int = 50
    unknown_ids: dict[int, int] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.problem_count == 0

    def add(self, text: str) -> None:
        self.problem_count += 1
        if len(self.problems) < self.max_problems:
            self.problems.append(text)

    def describe(self) -> str:
        counts = ", ".join(f"{v} {k}" for k, v in self.checked.items())
        unknown = ""
        if self.unknown_ids:
            ids = ", ".join(f"{k} ({n}x)" for k, n in sorted(self.unknown_ids.items()))
            unknown = f"\n  frames with message ids unknown to the dialect, kept raw: {ids}"
        if self.ok:
            return f"{self.path}: valid ({counts}){unknown}"
        lines = [f"{self.path}: INVALID, {self.problem_count} problem(s) ({counts}){unknown}"]
        lines += [f"  - {p}" for p in self.problems]
        if self.problem_count > len(self.problems):
            lines.append(f"  ... and {self.problem_count - len(self.problems)} more")
        return "\n".join(lines)


def _pymavlink_parser() -> Any:
    mav = codec.mavlink.MAVLink(None)
    mav.robust_parsing = False
    return mav


def validate_log(path: str | Path) -> ValidationReport:
    """Check a log thoroughly (see the module doc); never raises for a bad file.

    Raises:
        LogError: only if the file cannot be opened at all (missing, empty, not MCAP).
    """
    path = Path(path)
    report = ValidationReport(path)
    log = open_log(path)  # LogError for missing, empty, not MCAP
    with log:
        if not log.finished:
            report.add(f"not a finished MCAP file: {log.damage}")
        _check_structure(log, report)
        _check_messages(log, report)
    return report


def _check_structure(log: LogFile, report: ValidationReport) -> None:
    if log.finished:
        summary = log.summary
        if summary is None:
            report.add("no summary section")
            return
        if summary.statistics is None:
            report.add("summary has no statistics record")
        if not summary.chunk_indexes and summary.statistics is not None and summary.statistics.message_count:
            report.add("summary has no chunk indexes")
        for index in summary.chunk_indexes:
            if index.uncompressed_size > MAX_CHUNK_BYTES:
                report.add(
                    f"chunk at byte {index.chunk_start_offset}: its index claims {index.uncompressed_size} "
                    f"bytes uncompressed (over {MAX_CHUNK_BYTES >> 20} MiB)"
                )
            if not index.message_index_offsets:
                report.add(f"chunk at byte {index.chunk_start_offset} has no message indexes")
        with McapFile(log.path) as mcap:
            problem = mcap.summary_crc_problem()
            if problem:
                report.add(problem)
            _check_message_indexes(mcap, summary.chunk_indexes, report)
        names = {m.name for m in summary.metadata_indexes}
        if "run" not in names and "import" not in names:  # a flight's record, or an imported autopilot log's
            report.add("no 'run' metadata record in the metadata index")
    elif "run" not in log.metadata and "import" not in log.metadata:
        report.add("no 'run' metadata record")
    for ch in log.channels:
        report.checked["channels"] = report.checked.get("channels", 0) + 1
        if not ch.schema_name:
            report.add(f"channel {ch.topic} has no schema")
            continue
        if ch.schema_encoding != "jsonschema":
            report.add(f"channel {ch.topic}: schema encoding {ch.schema_encoding!r}, expected 'jsonschema'")
        if ch.message_encoding != "json":
            report.add(f"channel {ch.topic}: message encoding {ch.message_encoding!r}, expected 'json'")
        try:
            schema = json.loads(ch.schema_data)
            if not isinstance(schema, dict):
                raise ValueError("not a JSON object")
        except ValueError as exc:
            report.add(f"channel {ch.topic}: schema is not valid JSON ({exc})")


def _check_message_indexes(mcap: McapFile, chunk_indexes: Any, report: ValidationReport) -> None:
    """Every chunk's MessageIndex records list exactly its messages (log time, offset)."""
    checked = 0
    for ci in chunk_indexes:
        where = f"chunk at byte {ci.chunk_start_offset}"
        try:
            op, body, end = mcap.record_at(ci.chunk_start_offset)
            if op != OP_CHUNK:
                raise ValueError(f"no chunk record at byte {ci.chunk_start_offset} (opcode 0x{op:02x})")
            actual = message_entries(mcap.inflate(body, end).data)
        except (ValueError, struct.error) as exc:
            report.add(f"{where}: unreadable for the message-index check ({type(exc).__name__}: {exc})")
            continue
        unindexed = sorted(set(actual) - set(ci.message_index_offsets))
        if unindexed:
            report.add(f"{where}: messages of channels {unindexed} have no message index")
        for channel, index_offset in ci.message_index_offsets.items():
            try:
                op, body, end = mcap.record_at(index_offset)
                if op != OP_MESSAGE_INDEX:
                    raise ValueError(f"opcode 0x{op:02x}")
                channel_id, entries = message_index(mcap.buf, body, end)
            except (ValueError, struct.error):
                channel_id, entries = -1, None
            if entries is None or channel_id != channel:
                report.add(f"{where}: no message index record of channel {channel} at byte {index_offset}")
                continue
            if sorted(map(tuple, entries.tolist())) != sorted(actual.get(channel, [])):
                report.add(f"{where}: message index of channel {channel} does not match its messages")
            checked += 1
    report.checked["message_indexes"] = checked


def _check_messages(log: LogFile, report: ValidationReport) -> None:
    last_time: dict[str, int] = {}
    counted: dict[int, int] = defaultdict(int)
    pending: dict[tuple[str, str], deque[dict[str, Any]]] = defaultdict(deque)
    decoded_seen: dict[tuple[str, str], deque[tuple[int, dict[str, Any]]]] = defaultdict(deque)
    mav = _pymavlink_parser()
    n_messages = n_frames = n_decoded = n_steps = 0
    try:
        for message in log.iter_messages():
            n_messages += 1
            counted[message.channel_id] += 1
            topic = message.topic
            prev = last_time.get(topic)
            if prev is not None and message.log_time_ns < prev:
                report.add(f"{topic}: log time goes back by {(prev - message.log_time_ns) * 1e-9:.6f} s")
            last_time[topic] = message.log_time_ns
            try:
                data = message.json()
            except ValueError as exc:
                report.add(f"{topic}: message at {message.log_time_ns} is not JSON ({exc})")
                continue
            if topic == TOPIC_RAW:
                n_frames += 1
                expected = _check_raw_frame(data, mav, report, message.log_time_ns)
                if expected is not None:
                    key, fields = expected
                    if decoded_seen[key]:
                        _compare_decoded(key, *decoded_seen[key].popleft(), fields, report)
                    else:
                        pending[key].append(fields)
            elif topic.startswith(("/mavlink/rx/", "/mavlink/tx/", OTHER_SYSTEM_PREFIX)):
                n_decoded += 1
                _, _, d, name = topic.split("/")
                key = ("rx" if d.startswith("sys") else d, name)  # another system's: received
                if pending[key]:
                    _compare_decoded(key, message.log_time_ns, data, pending[key].popleft(), report)
                else:
                    decoded_seen[key].append((message.log_time_ns, data))
            elif topic == TOPIC_STEP:
                n_steps += 1
                try:
                    step_from_dict(data)
                except (KeyError, ValueError, TypeError) as exc:
                    report.add(f"{topic}: malformed step record at {message.log_time_ns} ({exc})")
    except LogError as exc:
        report.add(str(exc))
    for key, rest in decoded_seen.items():
        if rest:
            report.add(f"/mavlink/{key[0]}/{key[1]}: {len(rest)} decoded message(s) without a raw frame")
    for key, rest in pending.items():
        if rest:
            report.add(f"/mavlink/{key[0]}/{key[1]}: {len(rest)} raw frame(s) without a decoded message")
    for ch in log.channels:
        if log.finished and counted.get(ch.id, 0) != ch.message_count:
            report.add(
                f"{ch.topic}: statistics say {ch.message_count} messages, "
                f"the data holds {counted.get(ch.id, 0)}"
            )
    report.checked.update(messages=n_messages, frames=n_frames, decoded=n_decoded, steps=n_steps)


def _compare_decoded(
    key: tuple[str, str], t_ns: int, got: dict[str, Any], want: dict[str, Any], report: ValidationReport
) -> None:
    if got != want:
        diff = sorted(k for k in set(got) | set(want) if got.get(k) != want.get(k))
        report.add(
            f"/mavlink/{key[0]}/{key[1]} at {t_ns}: decoded message differs from its raw frame "
            f"(fields {', '.join(diff[:6])})"
        )


def _check_raw_frame(
    data: Any, mav: Any, report: ValidationReport, t_ns: int
) -> tuple[tuple[str, str], dict[str, Any]] | None:
    try:
        raw = base64.b64decode(data["frame_b64"], validate=True)
        direction = data["dir"]
        if direction not in ("rx", "tx"):
            raise ValueError(f"bad direction {direction!r}")
    except (KeyError, ValueError, TypeError) as exc:
        report.add(f"{TOPIC_RAW} at {t_ns}: malformed raw frame record ({exc})")
        return None
    try:
        msg = mav.decode(bytearray(raw))
    except Exception as exc:
        report.add(f"{TOPIC_RAW} at {t_ns}: pymavlink rejects the frame ({exc})")
        return None
    if msg.get_type() == "UNKNOWN" or codec.message_spec(msg.get_msgId()) is None:
        # A well-formed frame of an id the dialect lacks (another dialect's, or a hostile
        # sender's): valid as recorded raw under its own header id, with no decoded message.
        try:
            header_id = codec.header_values(raw)[1]
        except codec.FrameDecodeError as exc:
            report.add(f"{TOPIC_RAW} at {t_ns}: malformed frame ({exc})")
            return None
        if data.get("msgid") != header_id or data.get("name"):
            report.add(
                f"{TOPIC_RAW} at {t_ns}: a frame of id {header_id}, unknown to the dialect, recorded as "
                f"id {data.get('msgid')} name {data.get('name')!r}"
            )
        else:
            report.unknown_ids[header_id] = report.unknown_ids.get(header_id, 0) + 1
        return None
    header = msg.get_header()
    recorded = (data.get("msgid"), data.get("name"), data.get("sysid"), data.get("compid"), data.get("seq"))
    actual = (msg.get_msgId(), msg.get_type(), header.srcSystem, header.srcComponent, header.seq)
    if recorded != actual or data.get("len") != header.mlen:
        report.add(f"{TOPIC_RAW} at {t_ns}: header fields {recorded} do not match the frame {actual}")
    return (direction, msg.get_type()), schemas.normalize_fields(schemas.fields_of_message(msg))


# --- recover ------------------------------------------------------------------------


@dataclass(frozen=True)
class RecoverReport:
    """What :func:`recover_log` recovered.

    Attributes:
        source, output: the damaged file and the finished copy.
        messages: messages recovered per topic.
        first_ns, last_ns: span of the recovered messages [ns].
        source_finished: the source was already a finished file.
        scan: the scan of the source (lost bytes, corrupt chunks, why it stopped).
        metadata_records, attachments: records copied.
    """

    source: Path
    output: Path
    messages: dict[str, int]
    first_ns: int
    last_ns: int
    source_finished: bool
    scan: ScanReport
    metadata_records: int
    attachments: int

    @property
    def total_messages(self) -> int:
        return sum(self.messages.values())

    @property
    def span_s(self) -> float:
        return max(0, self.last_ns - self.first_ns) * 1e-9

    def describe(self) -> str:
        lines = [
            f"recovered {self.total_messages} messages on {len(self.messages)} topics, "
            f"{self.span_s:.3f} s of data, into {self.output}",
        ]
        if self.scan.footer and not self.scan.corrupt_chunks:
            lines.append("nothing lost: the source was complete")
        else:
            lost = [f"{self.scan.bytes_lost} trailing bytes"] if self.scan.bytes_lost else []
            if self.scan.corrupt_chunks:
                lost.append(f"{self.scan.corrupt_chunks} corrupt chunk(s)")
            if lost:
                lines.append("lost: " + ", ".join(lost) + f" ({self.scan.describe()})")
            else:
                lines.append(
                    f"lost: the summary (rebuilt) and whatever the recording process had not yet written "
                    f"when it stopped, which never reached the file and cannot be counted (for ucfas-mav's "
                    f"recorder at most its last 0.85 s); every byte that reached the file is recovered "
                    f"({self.scan.describe()})"
                )
            lost_a, lost_b = self.scan.lost_start_ns, self.scan.lost_end_ns
            if lost_b > lost_a > 0:
                a_s, b_s = (lost_a - self.first_ns) * 1e-9, (lost_b - self.first_ns) * 1e-9
                where = f" from +{a_s:.3f} s to +{b_s:.3f} s" if self.first_ns else ""
                lines.append(f"the truncated chunk held {(lost_b - lost_a) * 1e-9:.3f} s of messages{where}")
        return "\n".join(lines)


def recover_log(source: str | Path, output: str | Path, *, overwrite: bool = False) -> RecoverReport:
    """Write every readable message, schema, channel, metadata record and attachment of
    ``source`` (complete, intact chunks) into a new, finished file ``output``.

    A ``recovery`` metadata record describes what was lost.

    Raises:
        LogError: the source is missing, empty or not MCAP; the output exists (without
            ``overwrite``) or is the source; nothing at all could be recovered.
    """
    source, output = Path(source), Path(output)
    if source.exists() and output.exists() and output.resolve() == source.resolve():
        raise LogError(f"{output}: the output must differ from the source")
    if output.exists() and not overwrite:
        raise LogError(f"{output}: exists (use --force to overwrite)")
    mcap = McapFile(source)  # LogError for missing, empty, not MCAP
    scan = mcap.report
    tmp = output.with_name(output.name + ".partial")
    counts: dict[str, int] = defaultdict(int)
    first_ns = last_ns = 0
    n_meta = n_att = 0
    schema_map: dict[int, int] = {}
    channel_map: dict[int, int] = {}
    channel_topic: dict[int, str] = {}
    pending_channels: dict[int, Channel] = {}
    schema_records: dict[int, Schema] = {}
    try:
        if not output.parent.is_dir():
            raise LogError(
                f"{output}: the output directory {output.parent} does not exist or is not a directory"
            )
        with open(tmp, "wb") as stream:
            writer = Writer(stream, compression=CompressionType.ZSTD)
            writer.start(profile=PROFILE, library="ucfas-mav log recover")

            def channel_id(old: int) -> int | None:
                new = channel_map.get(old)
                if new is not None:
                    return new
                ch = pending_channels.get(old)
                if ch is None:
                    return None
                schema_id = 0
                if ch.schema_id:
                    schema_id = schema_map.get(ch.schema_id, 0)
                    if not schema_id and ch.schema_id in schema_records:
                        s = schema_records[ch.schema_id]
                        schema_id = writer.register_schema(s.name, s.encoding, s.data)
                        schema_map[ch.schema_id] = schema_id
                new = writer.register_channel(ch.topic, ch.message_encoding, schema_id, dict(ch.metadata))
                channel_map[old] = new
                channel_topic[old] = ch.topic
                return new

            def handle(record: object) -> None:
                nonlocal first_ns, last_ns, n_meta, n_att
                if isinstance(record, Message):
                    cid = channel_id(record.channel_id)
                    if cid is None:
                        return
                    writer.add_message(
                        cid, record.log_time, record.data, record.publish_time, record.sequence
                    )
                    counts[channel_topic[record.channel_id]] += 1
                    if first_ns == 0 or record.log_time < first_ns:
                        first_ns = record.log_time
                    last_ns = max(last_ns, record.log_time)
                elif isinstance(record, Schema):
                    schema_records.setdefault(record.id, record)
                elif isinstance(record, Channel):
                    pending_channels.setdefault(record.id, record)
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, dict(record.metadata))
                    n_meta += 1
                elif isinstance(record, Attachment):
                    writer.add_attachment(
                        record.create_time, record.log_time, record.name, record.media_type, record.data
                    )
                    n_att += 1

            for record in mcap.parsed():
                handle(record)
            writer.add_metadata(
                "recovery",
                {
                    "source": str(source),
                    "source_bytes": str(scan.bytes_total),
                    "bytes_lost": str(scan.bytes_lost if not scan.footer else 0),
                    "corrupt_chunks": str(scan.corrupt_chunks),
                    "stop_reason": scan.stop_reason,
                    "messages": str(sum(counts.values())),
                    "first_log_time_ns": str(first_ns),
                    "last_log_time_ns": str(last_ns),
                },
            )
            writer.finish()
        if not counts and not n_meta:
            raise LogError(f"{source}: nothing recoverable ({scan.describe() or 'no complete chunk'})")
        os.replace(tmp, output)
    finally:
        mcap.close()
        if tmp.exists():
            tmp.unlink()
    return RecoverReport(
        source=source,
        output=output,
        messages=dict(counts),
        first_ns=first_ns,
        last_ns=last_ns,
        source_finished=scan.footer,
        scan=scan,
        metadata_records=n_meta,
        attachments=n_att,
    )


# --- export -------------------------------------------------------------------------


def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else k, v, out)
    elif isinstance(value, list):
        for i, v in enumerate(value):
            _flatten(f"{prefix}.{i}", v, out)
    else:
        out[prefix] = value


def _message_columns(name: str) -> list[str]:
    spec = codec.message_spec_by_name(name)
    if spec is None:
        return []
    columns = []
    for f in spec.fields:
        if f.array_length and not f.is_string:
            columns += [f"{f.name}.{i}" for i in range(f.array_length)]
        else:
            columns.append(f.name)
    return [*columns, "_sysid", "_compid", "_seq"]


def _make_dir(path: Path) -> None:
    """``mkdir -p``; a non-directory in the way is NotADirectoryError naming it (mkdir says
    FileExistsError, which reads as if the directory were the problem)."""
    try:
        path.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise NotADirectoryError(errno.ENOTDIR, "exists and is not a directory", str(path)) from None


def export_csv(log: LogFile, out_dir: str | Path) -> list[Path]:
    """One CSV per decoded message type and direction (``rx_ATTITUDE.csv``: columns
    ``host_time_ns``, then the fields, arrays as ``name.0``, ``name.1``...) and
    ``ucfas_step.csv`` (``log_time_ns``, then the step record's flattened columns such as
    ``state.position_ned_m.0``). Non-finite floats are written as ``nan``/``inf``/``-inf``.

    Returns the files written, sorted.
    """
    out_dir = Path(out_dir)
    _make_dir(out_dir)
    files: dict[str, tuple[Any, csv.writer, list[str]]] = {}
    written: list[Path] = []
    steps: list[dict[str, Any]] = []
    step_columns: dict[str, None] = {}

    def cell(v: Any) -> Any:
        if isinstance(v, str) and v in (schemas.NAN_STR, schemas.INF_STR, schemas.NEG_INF_STR):
            return repr(schemas.decode_float(v))
        if v is None:
            return ""
        return v

    try:
        for message in log.iter_messages():
            topic = message.topic
            if topic.startswith(("/mavlink/rx/", "/mavlink/tx/")):
                entry = files.get(topic)
                if entry is None:
                    _, _, d, name = topic.split("/")
                    path = out_dir / f"{d}_{name}.csv"
                    handle = open(path, "w", newline="")  # noqa: SIM115 - closed below
                    w = csv.writer(handle)
                    columns = _message_columns(name)
                    w.writerow(["host_time_ns", *columns])
                    entry = files[topic] = (handle, w, columns)
                    written.append(path)
                handle, w, columns = entry
                flat: dict[str, Any] = {}
                _flatten("", message.json(), flat)
                w.writerow([message.publish_time_ns, *(cell(flat.get(c)) for c in columns)])
            elif topic == TOPIC_STEP:
                flat = {"log_time_ns": message.log_time_ns}
                _flatten("", message.json(), flat)
                for key in flat:
                    step_columns.setdefault(key, None)
                steps.append(flat)
    finally:
        for handle, _w, _c in files.values():
            handle.close()
    if steps:
        path = out_dir / "ucfas_step.csv"
        columns = list(step_columns)
        with open(path, "w", newline="") as handle:
            w = csv.writer(handle)
            w.writerow(columns)
            for row in steps:
                w.writerow([cell(row.get(c)) for c in columns])
        written.append(path)
    return sorted(written)


def export_tlog(log: LogFile, output: str | Path, *, direction: Direction | None = None) -> int:
    """Write the raw frames (both directions, or one) as a ``.tlog``: per frame the host
    time as 8-byte big-endian microseconds since the epoch, then the frame bytes, in
    host-time order. Returns the number of frames."""
    frames = list(log.iter_frames(direction))
    frames.sort(key=lambda fr: fr.host_time_ns)  # stable: equal times keep file order
    pack = struct.Struct(">Q").pack
    output = Path(output)
    _make_dir(output.parent)
    with open(output, "wb") as f:
        for fr in frames:
            f.write(pack(fr.host_time_ns // 1000))
            f.write(fr.raw)
    return len(frames)
