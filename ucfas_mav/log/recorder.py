"""Crash-safe MCAP recording of every MAVLink exchange and every control step.

One :class:`Recorder` per run. The caller's methods (:meth:`Recorder.frame`,
:meth:`Recorder.step`, :meth:`Recorder.log`) only append to a bounded queue (a few
microseconds, never blocking, never raising, safe from any thread).

Writers (``writer=``):

* ``"process"`` (default on Linux): the caller packs each item into a compact binary
  record (a few microseconds per step); a feeder thread pipes them every
  ``feed_interval_s`` (0.1 s) to a forked writer process (nice +10) that decodes, encodes
  JSON (``orjson``) and writes zstd chunks with the ``mcap`` Writer, on another core. The
  writer works in batches, napping ``writer_batch_s`` (0.25 s) in between while the data
  waits in the kernel's pipe buffer: a few long bursts disturb a CPU-bound control loop
  far less than many short ones. If the recording process dies, even by SIGKILL, the
  writer drains the pipe and finishes the file itself (losing only what the feeder had
  not piped yet).
* ``"thread"`` (elsewhere, or if fork fails): the same work in one thread of the process.

The open chunk is closed and written out (``Writer.flush()``) every ``flush_interval_s``
(0.5 s), so if the writer itself is killed too (or the machine) at most
``feed_interval_s + writer_batch_s + flush_interval_s`` (0.85 s) is lost; recover the rest
with ``ucfas-mav log recover``. The file is finished (summary, indexes, footer) by
:meth:`Recorder.close`, by the context manager, at interpreter exit (atexit) and, when
``install_signal_handlers=True``, on SIGINT/SIGTERM (the previous handlers are chained
afterwards). If the disk stalls and the queue fills up, new items are dropped and
counted; malformed items (a float time, an unknown direction) likewise. The counts are in
the :class:`RecorderSummary`, in a ``foxglove.Log`` warning and in the ``summary`` metadata.

Layout (every channel ``json`` with a ``jsonschema`` schema; log time = host time [ns]):

* ``/mavlink/raw``: every frame byte-exact (``frame_b64``) with ``dir`` rx/tx and its header.
* ``/mavlink/rx/<NAME>``, ``/mavlink/tx/<NAME>``: the decoded fields (+ ``_sysid``,
  ``_compid``, ``_seq``), schema generated from the MAVLink definition (:mod:`ucfas_mav.log.schemas`).
* ``/mavlink/rejected``: bytes the MAVLink parser rejected (bad CRC, bad signature,
  garbage), byte-exact (``bytes_b64``) with its ``reason`` and what the header says.
* ``/ucfas/step``: one :class:`ucfas_mav.core.types.StepRecord` per control step (:func:`step_to_dict`).
* ``/ucfas/heartbeat_believed``: each HEARTBEAT of the vehicle's ids the bridge believed (the
  heartbeat gate's verdict), at the frame's receive time with its sequence number
  (:meth:`Recorder.heartbeat`).
* ``/foxglove/tf`` (``foxglove.FrameTransform`` ``enu`` -> ``base_link``, FLU body),
  ``/foxglove/setpoint`` (``foxglove.PoseInFrame``: reference position and yaw),
  ``/foxglove/path_flown``, ``/foxglove/path_reference`` (``foxglove.PosesInFrame``, ENU),
  ``/foxglove/log`` (``foxglove.Log``).
* Metadata ``run`` (:class:`RunMetadata`) at the start with what is known then, again
  whenever the caller learns more (:meth:`Recorder.update_metadata`: the vehicle after the
  handshake, the outcome before closing; each further record carries the keys that changed,
  readers merge them in file order: :class:`~ucfas_mav.log.format.RunMetadata`). Until the
  run gives its outcome the records say ``outcome`` "incomplete: no final record" (what a
  killed run's log keeps); a recorder closed without one clears it. ``summary`` at the end;
  the configuration TOML, once known, as attachment ``config.toml``.

Each channel's log time is made non-decreasing (a frame stamped by another thread a few
microseconds earlier than the previous one is logged at the previous time); the caller's
exact host time is always kept as the message's publish time.
"""

from __future__ import annotations

import atexit
import base64
import contextlib
import dataclasses
import json
import logging
import math
import os
import re
import select
import signal
import struct
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from ucfas_mav.core import clock, frames
from ucfas_mav.core.class_spec import class_spec
from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.logs import GuardedHandler
from ucfas_mav.core.types import (
    FlightPhase,
    StepRecord,
)
from ucfas_mav.log import live as live_view
from ucfas_mav.log import schemas
from ucfas_mav.log._mcap_sink import MessageSink
from ucfas_mav.log.format import (
    BODY_FRAME,
    CLOCK_METADATA,
    INCOMPLETE_OUTCOME,
    PROFILE,
    TOPIC_HEARTBEAT_BELIEVED,
    TOPIC_LOG,
    TOPIC_PATH_FLOWN,
    TOPIC_PATH_REFERENCE,
    TOPIC_RAW,
    TOPIC_REJECTED,
    TOPIC_SETPOINT,
    TOPIC_STEP,
    TOPIC_TF,
    WORLD_FRAME,
    Direction,
    LogLevel,
    RunMetadata,
    _jsonable,
    _log_level,
    _step_floats,
    _step_tree,
    step_to_dict,
)
from ucfas_mav.mavlink import codec
from ucfas_mav.mavlink.codec import mavlink as _dialect

#: pymavlink's message for bytes its parser rejected (the bridge and the vehicle share the dialect).
_BAD_DATA = _dialect.MAVLink_bad_data


class RecorderError(UcfasError, RuntimeError):
    """The recorder cannot start (file exists, directory not writable, wrong thread)."""


class LogExistsError(RecorderError):
    """The log file to create exists already."""


def _safe_vehicle(vehicle: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", vehicle).strip("-.") or "vehicle"


def default_log_path(logs_dir: str | Path, vehicle: str, stamp: str | None = None) -> Path:
    """``<logs_dir>/YYYYmmdd-HHMMSS_<vehicle>.mcap`` (UTC now, or ``stamp``), not yet existing.

    The vehicle name is reduced to ``[A-Za-z0-9_.-]``; if the name is taken (two runs in
    the same second) ``-2``, ``-3``, ... is appended.
    """
    safe = _safe_vehicle(vehicle)
    stamp = stamp or time.strftime("%Y%m%d-%H%M%S", time.gmtime())
    base = Path(logs_dir) / f"{stamp}_{safe}"
    path = base.with_name(base.name + ".mcap")
    n = 2
    while path.exists():
        path = base.with_name(f"{base.name}-{n}.mcap")
        n += 1
    return path


_STAMPED_NAME = re.compile(r"^(\d{8}-\d{6})_.+\.mcap$")


def new_log_recorder(
    logs_dir: str | Path, vehicle: str, metadata: RunMetadata | None = None, **options: Any
) -> Recorder:
    """A :class:`Recorder` on a new :func:`default_log_path` in ``logs_dir`` (its ``path``
    says which). Two processes starting in the same second each get a file of their own:
    a name taken between the check and the exclusive create is skipped.

    ``options`` are :class:`Recorder`'s keyword arguments. Raises :class:`RecorderError`.
    """
    for _attempt in range(1000):
        try:
            return Recorder(default_log_path(logs_dir, vehicle), metadata, **options)
        except LogExistsError:
            continue
    raise RecorderError(f"no free log file name in {logs_dir}")


# --- the recorder -------------------------------------------------------------------


@dataclass(frozen=True)
class RecorderSummary:
    """What a finished recording holds.

    Attributes:
        path: the MCAP file.
        messages: messages written per topic.
        dropped: items dropped because the queue was full (disk stall) or after a write error.
        undecodable_frames: frames written raw only (not one whole frame of a known message).
        error: the write error that stopped the writer, or "".
        duration_s: first to last log time [s].
        finished: the file was finished (summary, indexes, footer written).
        malformed_items: items dropped because they were malformed (e.g. a float time);
            ``malformed_first`` describes the first one.
    """

    path: Path
    messages: dict[str, int]
    dropped: int
    undecodable_frames: int
    error: str
    duration_s: float
    finished: bool
    malformed_items: int = 0
    malformed_first: str = ""
    live: live_view.LiveStats | None = None

    @property
    def total_messages(self) -> int:
        return sum(self.messages.values())

    def describe(self) -> str:
        """One human line."""
        state = "finished" if self.finished else "NOT finished"
        text = (
            f"{self.path}: {self.total_messages} messages on {len(self.messages)} topics over "
            f"{self.duration_s:.1f} s, {state}"
        )
        if self.dropped:
            text += f", {self.dropped} dropped"
        if self.malformed_items:
            text += f" ({self.malformed_items} malformed, first: {self.malformed_first})"
        if self.error:
            text += f", error: {self.error}"
        if self.live is not None:
            text += f"; {self.live.describe()}"
        return text


_FRAME = 0
_STEP = 1
_LOG = 2
_REJECTED = 3
_METADATA = 4
_HEARTBEAT = 5


def _time_json(t_ns: int) -> dict[str, int]:
    sec, nsec = divmod(max(0, int(t_ns)), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _pose_json(position_ned_m: Any, euler_rad: Any) -> dict[str, Any]:
    x, y, z = frames.ned_to_enu(position_ned_m)
    qw, qx, qy, qz = frames.quat_frd_ned_to_flu_enu(frames.euler_zyx_to_quat(*euler_rad))
    return {"position": {"x": x, "y": y, "z": z}, "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}


def raw_frame_json(dir_s: str, header: codec.FrameHeader | None, name: str, raw: bytes) -> bytes:
    """The ``/mavlink/raw`` message: compact JSON, keys in the documented order (the same
    bytes ``json.dumps(..., separators=(",", ":"))`` gives, built directly: 3x faster)."""
    if header is None:
        return _raw_json(dir_s, 0, "", 0, 0, 0, 0, raw)
    return _raw_json(
        dir_s, header.msgid, name, header.sysid, header.compid, header.seq, header.payload_len, raw
    )


def _raw_json(
    dir_s: str, msgid: int, name: str, sysid: int, compid: int, seq: int, length: int, raw: bytes
) -> bytes:
    b64 = base64.b64encode(raw).decode("ascii")
    return (
        f'{{"dir":"{dir_s}","msgid":{msgid},"name":"{name}","sysid":{sysid},'
        f'"compid":{compid},"seq":{seq},"len":{length},"frame_b64":"{b64}"}}'
    ).encode()


_MSGID_ATTITUDE = 30


def _due(now_ns: int, next_ns: int, period_ns: int) -> bool:
    """A sample is due at vehicle time ``now_ns``: its time has come (within a thousandth of a
    period: float vehicle times), or the clock went back (a reboot)."""
    return now_ns + period_ns // 1000 >= next_ns or now_ns < next_ns - 2 * period_ns


def _vehicle_clock_span_ns(metadata: RunMetadata, log_time: str) -> int:
    """0 for host log times; else how long after a clock point a message may be logged [ns]:
    just under one control period (1 / ``metadata.rate_hz``, 4 ms without it)."""
    if log_time not in ("auto", "host", "vehicle"):
        raise RecorderError(f"log_time must be 'auto', 'host' or 'vehicle', got {log_time!r}")
    lockstep = str(metadata.extra.get("lockstep", "")).strip().lower() in ("true", "1", "yes")
    if log_time == "host" or (log_time == "auto" and not lockstep):
        return 0
    rate = metadata.rate_hz
    period_ns = round(1e9 / rate) if rate and math.isfinite(rate) and rate > 0 else 4_000_000
    return max(1, period_ns - 1000)


# --- the writer core: everything that touches the MCAP file ---------------------------


@dataclass(frozen=True)
class _Options:
    flush_interval_s: float
    feed_interval_s: float
    writer_batch_s: float
    fox_period_ns: int
    path_period_ns: int
    path_publish_ns: int
    path_max: int
    #: log time on the vehicle clock, messages at most this long after a clock point [ns]
    #: (0: log time is host time)
    vehicle_clock_span_ns: int = 0
    #: live view: where its server listens (None: off) and the name it shows
    live: live_view.LiveAddress | None = None
    live_name: str = "ucfas-mav"


class _WriterCore:
    """JSON encoding and MCAP writing, run by exactly one thread or one child process."""

    def __init__(self, writer: Writer, stream: Any, options: _Options) -> None:
        self.writer = writer
        # the live view is a second sink of the same messages (off: the plain sink, no extra work)
        self.sink = live_view.LiveTeeSink(writer) if options.live is not None else MessageSink(writer)
        self.live_server: live_view.LiveServer | None = None
        self.live_error = ""
        self.sink.clock_span_ns = options.vehicle_clock_span_ns
        self.vehicle_clock = options.vehicle_clock_span_ns > 0
        self._add = self.sink.put  # (channel id, host time [ns], data): the hot path
        self.stream = stream
        self.opt = options
        self.channels: dict[str, int] = {}
        self.live_channels: dict[str, tuple[int, str, bytes]] = {}
        self.raw_cid: int | None = None
        self.frame_cids: dict[str, dict[int, int]] = {"rx": {}, "tx": {}}  # msgid -> channel
        self.step_cid: int | None = None
        self.schema_ids: dict[str, int] = {}
        self.undecodable = 0
        self.next_fox_ns = 0
        self.next_path_sample_ns = 0
        self.next_path_publish_ns = 0
        self.path_flown: deque[dict[str, Any]] = deque(maxlen=options.path_max)
        self.path_reference: deque[dict[str, Any]] = deque(maxlen=options.path_max)
        self.paths_dirty = False
        self.last_flush = time.monotonic()

    @property
    def dirty(self) -> bool:
        """Messages not flushed yet."""
        return self.sink.dirty

    @property
    def first_ns(self) -> int | None:
        """Earliest log time written [ns] (None before the first message)."""
        self.sink.sync()
        return self.sink.first_ns

    @property
    def last_ns(self) -> int:
        """Latest log time written [ns] (0 before the first message)."""
        self.sink.sync()
        return self.sink.last_ns

    def start_live(self) -> None:
        """Start the live view's server, if asked for, where this core runs (after the fork: the
        SDK's threads do not survive one). A failure is reported at the end; the file goes on."""
        if self.opt.live is None:
            return
        try:
            self.live_server = live_view.LiveServer(self.opt.live, self.opt.live_name)
        except Exception as exc:
            self.live_error = str(exc)
            return
        for topic, (cid, schema_name, data) in self.live_channels.items():  # none yet, normally
            self.live_server.channel(cid, topic, schema_name, data)
        self.sink.live = self.live_server  # type: ignore[attr-defined]

    def close_live(self) -> dict[str, Any] | None:
        """Stop the live view; its :class:`live_view.LiveStats` as a dict (None when off)."""
        if self.opt.live is None:
            return None
        server, self.live_server = self.live_server, None
        if server is None:
            error = self.live_error or "not started"
            return live_view.LiveStats(str(self.opt.live), 0, 0, 0, error).as_dict()
        failed = self.sink.live is None  # type: ignore[attr-defined]
        self.sink.live = None  # type: ignore[attr-defined]
        stats = server.close().as_dict()
        if failed:
            stats["error"] = "sending failed; stopped"
        return stats

    def maybe_flush(self) -> None:
        now = time.monotonic()
        if self.sink.dirty and now - self.last_flush >= self.opt.flush_interval_s:
            self.sink.sync()
            self.writer.flush()
            self.last_flush = now
            self.sink.dirty = False

    def _channel(self, topic: str, schema_name: str, schema: dict[str, Any] | None) -> int:
        self.sink.sync()  # the Writer may close the chunk: the buffered messages go first
        schema_id = self.schema_ids.get(schema_name)
        data = schemas.schema_bytes(schema or {})
        if schema_id is None:
            schema_id = self.writer.register_schema(schema_name, "jsonschema", data)
            self.schema_ids[schema_name] = schema_id
        cid = self.writer.register_channel(topic, "json", schema_id)
        self.channels[topic] = cid
        self.sink.channel(cid)
        if self.opt.live is not None:
            self.live_channels[topic] = (cid, schema_name, data)
            if self.live_server is not None:
                self.live_server.channel(cid, topic, schema_name, data)
        return cid

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic (topics in the order of their first message)."""
        self.sink.sync()
        n = self.sink.counts
        return {topic: n[cid] for topic, cid in self.channels.items() if n[cid]}

    def _add_fixed(
        self, topic: str, schema_name: str, schema: dict[str, Any], t_ns: int, message: Any
    ) -> None:
        cid = self.channels.get(topic)
        if cid is None:
            cid = self._channel(topic, schema_name, schema)
        self._add(cid, t_ns, schemas.dumps(message))

    def frame(self, dir_s: str, raw: bytes, t_ns: int) -> None:
        try:
            header, name, data = schemas.frame_json(raw)
        except codec.FrameDecodeError:
            self.undecodable += 1
            try:
                header = codec.header_values(raw)
            except codec.FrameDecodeError:
                header = (0, 0, 0, 0, 0, 0, False, 0)
            name, data = "", None
        _version, msgid, sysid, compid, seq, length = header[:6]
        if msgid == _MSGID_ATTITUDE and self.vehicle_clock and data is not None:
            # the vehicle's state time (received by the bridge, sent by the vehicle's own
            # recording): the first payload field, uint32 time_boot_ms (a MAVLink 2 payload may
            # be cut after its last non-zero byte)
            start = 10 if raw[0] == 0xFD else 6
            ms = int.from_bytes(raw[start : start + min(4, length)], "little")
            self.sink.clock(t_ns, ms * 1_000_000)
        cid = self.raw_cid
        if cid is None:
            cid = self.raw_cid = self._channel(TOPIC_RAW, "ucfas.MavlinkRawFrame", schemas.RAW_FRAME_SCHEMA)
        self._add(cid, t_ns, _raw_json(dir_s, msgid, name, sysid, compid, seq, length, raw))
        if data is None:
            return
        by_id = self.frame_cids[dir_s]
        cid = by_id.get(msgid)
        if cid is None:
            cid = by_id[msgid] = self._channel(
                f"/mavlink/{dir_s}/{name}", f"mavlink.{name}", schemas.message_schema(name)
            )
        self._add(cid, t_ns, data)

    def step(self, record: StepRecord, t_ns: int) -> None:
        """One step from its record (thread writer)."""
        self.step_tree(step_to_dict(record), _step_floats(record), t_ns)

    def step_tree(self, tree: dict[str, Any], f: tuple[float, ...], t_ns: int, finite: bool = False) -> None:
        """One step: its ``/ucfas/step`` tree and its :func:`_step_floats` numbers
        (``finite``: the caller checked that the tree holds no NaN or infinity)."""
        cid = self.step_cid
        if cid is None:
            cid = self.step_cid = self._channel(TOPIC_STEP, "ucfas.Step", schemas.STEP_SCHEMA)
        if self.vehicle_clock and math.isfinite(f[0]) and f[0] >= 0.0:
            self.sink.clock(t_ns, round(f[0] * 1e9))
        self._add(cid, t_ns, schemas.dumps_finite(tree) if finite else schemas.dumps(tree))
        opt = self.opt
        # the Foxglove pose and the paths are sampled on vehicle time (a lockstep flight runs
        # faster than the host's clock: on host time its spiral would be a coarse polygon and
        # its pose would jump at flight speed); a vehicle clock that went back (a reboot)
        # starts sampling afresh
        v_ns = round(f[0] * 1e9) if math.isfinite(f[0]) else -(1 << 62)
        if not (
            (opt.fox_period_ns and _due(v_ns, self.next_fox_ns, opt.fox_period_ns))
            or (opt.path_period_ns and _due(v_ns, self.next_path_sample_ns, opt.path_period_ns))
            or (self.paths_dirty and t_ns >= self.next_path_publish_ns)
        ):
            return
        isfinite = math.isfinite
        state_ok = all(isfinite(v) for v in f[:13])
        if not (state_ok and isfinite(f[14]) and isfinite(f[15]) and isfinite(f[16])):
            return
        position, euler, ref_position = f[1:4], f[7:10], f[14:17]
        yaw = f[29] if isfinite(f[29]) else 0.0
        if opt.fox_period_ns and _due(v_ns, self.next_fox_ns, opt.fox_period_ns):
            self.next_fox_ns = v_ns + opt.fox_period_ns
            stamp = _time_json(self.sink.log_time_of(t_ns))
            body = _pose_json(position, euler)
            tf = {
                "timestamp": stamp,
                "parent_frame_id": WORLD_FRAME,
                "child_frame_id": BODY_FRAME,
                "translation": body["position"],
                "rotation": body["orientation"],
            }
            self._add_fixed(TOPIC_TF, "foxglove.FrameTransform", schemas.FOXGLOVE_FRAME_TRANSFORM, t_ns, tf)
            setpoint = {
                "timestamp": stamp,
                "frame_id": WORLD_FRAME,
                "pose": _pose_json(ref_position, (0.0, 0.0, yaw)),
            }
            self._add_fixed(
                TOPIC_SETPOINT, "foxglove.PoseInFrame", schemas.FOXGLOVE_POSE_IN_FRAME, t_ns, setpoint
            )
        if opt.path_period_ns and _due(v_ns, self.next_path_sample_ns, opt.path_period_ns):
            self.next_path_sample_ns = v_ns + opt.path_period_ns
            self.path_flown.append(_pose_json(position, euler))
            self.path_reference.append(_pose_json(ref_position, (0.0, 0.0, yaw)))
            self.paths_dirty = True
        if self.paths_dirty and t_ns >= self.next_path_publish_ns:
            self.next_path_publish_ns = t_ns + opt.path_publish_ns
            self._publish_paths(t_ns)

    def _publish_paths(self, t_ns: int) -> None:
        self.paths_dirty = False
        stamp = _time_json(self.sink.log_time_of(t_ns))
        for topic, poses in (
            (TOPIC_PATH_FLOWN, self.path_flown),
            (TOPIC_PATH_REFERENCE, self.path_reference),
        ):
            message = {"timestamp": stamp, "frame_id": WORLD_FRAME, "poses": list(poses)}
            self._add_fixed(topic, "foxglove.PosesInFrame", schemas.FOXGLOVE_POSES_IN_FRAME, t_ns, message)

    def rejected(self, dir_s: str, data: bytes, t_ns: int, reason: str) -> None:
        msgid, sysid, compid, seq = codec.header_ids(data)
        message = {
            "dir": dir_s,
            "reason": reason,
            "msgid": msgid,
            "sysid": sysid,
            "compid": compid,
            "seq": seq,
            "bytes_b64": base64.b64encode(data).decode("ascii"),
        }
        self._add_fixed(TOPIC_REJECTED, "ucfas.MavlinkRejected", schemas.REJECTED_SCHEMA, t_ns, message)

    def heartbeat(self, record: dict[str, Any], t_ns: int) -> None:
        """A believed heartbeat (``/ucfas/heartbeat_believed``), at its frame's receive time."""
        message = {k: record[k] for k in HEARTBEAT_FIELDS}
        self._add_fixed(TOPIC_HEARTBEAT_BELIEVED, "ucfas.HeartbeatBelieved",
                        schemas.HEARTBEAT_BELIEVED_SCHEMA, t_ns, message)

    def log(self, level: int, text: str, t_ns: int) -> None:
        message = {
            "timestamp": _time_json(self.sink.log_time_of(t_ns)),
            "level": level,
            "message": text,
            "name": "ucfas-mav",
            "file": "",
            "line": 0,
        }
        self._add_fixed(TOPIC_LOG, "foxglove.Log", schemas.FOXGLOVE_LOG, t_ns, message)

    def metadata(self, name: str, record: dict[str, str], t_ns: int, config_toml: str | None,
                 clock_span_ns: int) -> None:
        """A further metadata record (written out at once, with the messages before it), the
        configuration attachment if it came with it, and the switch to the vehicle clock if the
        run turned out to be lockstep (before the first clock point: earlier log times are host
        times, as they are before the first clock point anyway)."""
        self.sink.sync()
        if clock_span_ns and not self.vehicle_clock and self.sink.clock_anchor_ns is None:
            self.vehicle_clock = True
            self.sink.clock_span_ns = clock_span_ns
            self.writer.add_metadata(CLOCK_METADATA, {"log_time": "vehicle", "publish_time": "host"})
        if record:
            self.writer.add_metadata(name, record)
        if config_toml is not None:
            self.writer.add_attachment(t_ns, t_ns, "config.toml", "application/toml", config_toml.encode())
        self.writer.flush()  # rare and small: on disk at once, for a reader of the open file
        self.last_flush = time.monotonic()
        self.sink.dirty = False

    def finish(self, dropped: int | None, ended: str) -> dict[str, Any]:
        """Final paths, a drop warning, the ``summary`` metadata, then the MCAP summary."""
        t_end = self.last_ns or clock.host_time_ns()
        if self.paths_dirty:
            self._publish_paths(self.last_ns)
        if dropped:
            self.log(
                int(LogLevel.WARNING), f"recorder dropped {dropped} items (queue full: disk too slow)", t_end
            )
        first = self.first_ns if self.first_ns is not None else t_end
        self.sink.sync()
        live = self.close_live()
        self.writer.add_metadata(
            "summary",
            {
                "messages": schemas.dumps(self.counts).decode(),
                "total_messages": str(sum(self.counts.values())),
                "dropped": "unknown" if dropped is None else str(dropped),
                "undecodable_frames": str(self.undecodable),
                "rejected_frames": str(self.counts.get(TOPIC_REJECTED, 0)),
                "first_log_time_ns": str(first),
                "last_log_time_ns": str(self.last_ns),
                "end_time_ns": str(clock.host_time_ns()),
                "ended": ended,
                **({"live": schemas.dumps(live).decode()} if live is not None else {}),
            },
        )
        self.writer.finish()
        self.stream.flush()
        os.fsync(self.stream.fileno())
        return {**self.report(), "live": live}

    def report(self) -> dict[str, Any]:
        live = self.close_live() if self.live_server is not None else None
        return {
            "messages": dict(self.counts),
            "undecodable": self.undecodable,
            "first_ns": self.first_ns,
            "last_ns": self.last_ns,
            **({"live": live} if live is not None else {}),
        }


# --- binary records between the caller's process and the writer process -----------------
#
# Each record: kind (1 byte), body length (uint32), body.
#   F: direction (0 rx, 1 tx), host time [ns], raw frame
#   S: step header, 36 doubles (state 13, reference 19, command 4), limits,
#      diagnostics layout id (0: none, 0xFFFF: JSON follows), packed diagnostics
#   D: a diagnostics layout: id, then JSON {"type": "module:QualName", "fields": [[name, n], ...]}
#      (n = 0 for a number, else a tuple of n numbers)
#   L: level, host time [ns], UTF-8 text
#   M: further metadata: JSON {"name", "record", "t_ns", "config_toml", "clock_span_ns"}
#   H: a believed heartbeat: JSON {"t_ns", "record"} (HEARTBEAT_FIELDS)
#   C: close (number of items the caller dropped)

#: Scheduling niceness added to the writer process (a lower priority than the control loop).
WRITER_NICE = 10
#: Packed bytes the feeder holds while the writer process lags (beyond: the queue fills).
_FEED_CHUNK = 1 << 20  # the feeder takes no more while this much waits for the pipe

_REC = struct.Struct("<BI")
_FRAME_HEAD = struct.Struct("<Bq")
_FRAME_REC = struct.Struct("<BIBq")  # _REC + _FRAME_HEAD in one call
_STEP_HEAD = struct.Struct("<qBqqqddq36dqH")
_LOG_HEAD = struct.Struct("<Bq")
_PHASES = tuple(FlightPhase)
_PHASE_INDEX = {p: i for i, p in enumerate(_PHASES)}
_PHASE_VALUES = tuple(p.value for p in _PHASES)
_DIAG_JSON = 0xFFFF
_K_FRAME, _K_STEP, _K_LAYOUT, _K_LOG, _K_CLOSE = b"F"[0], b"S"[0], b"D"[0], b"L"[0], b"C"[0]
_K_REJECTED = b"R"[0]
_K_METADATA = b"M"[0]
_K_HEARTBEAT = b"H"[0]
_REJ_HEAD = struct.Struct("<BqH")  # direction, host time [ns], reason length
#: the fields of a believed heartbeat's record (those of ``HeartbeatReport`` a log keeps)
HEARTBEAT_FIELDS = ("seq", "how", "armed", "base_mode", "custom_mode", "system_status")


def _diag_layout(diagnostics: object) -> list[tuple[str, int]] | None:
    """Field layout of a dataclass of numbers and tuples of floats, else None.

    Per field: 0 a float, -1 an int, n > 0 a tuple of n floats.
    """
    if not dataclasses.is_dataclass(diagnostics) or isinstance(diagnostics, type):
        return None
    layout = []
    for f in dataclasses.fields(diagnostics):
        v = getattr(diagnostics, f.name)
        if isinstance(v, float):
            layout.append((f.name, 0))
        elif isinstance(v, int) and not isinstance(v, bool):
            layout.append((f.name, -1))
        elif (
            isinstance(v, tuple)
            and v
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        ):
            layout.append((f.name, len(v)))
        else:
            return None
    return layout


def _layout_struct(layout: list[tuple[str, int]]) -> struct.Struct:
    return struct.Struct("<" + "".join("q" if n < 0 else "d" * (n or 1) for _name, n in layout))


def _layout_builder(layout: list[tuple[str, int]]) -> Callable[[tuple[Any, ...]], dict[str, Any]]:
    """The diagnostics dict from a layout's unpacked values, as one compiled dict display."""
    items, i = [], 0
    for name, n in layout:
        if n <= 0:
            items.append(f"{name!r}: v[{i}]")
            i += 1
        else:
            items.append(f"{name!r}: list(v[{i}:{i + n}])")
            i += n
    return eval("lambda v: {" + ", ".join(items) + "}", {"list": list})  # keys are repr'd strings


class _Encoder:
    """Caller-side packing of items into binary records (the cheap part of recording).

    Each method returns one item's record(s) as bytes, for one atomic ``deque.append``. A
    new diagnostics layout is put on ``queue`` itself, under a lock, before any thread can
    use it, so its record always precedes the steps that refer to it.
    """

    def __init__(self, queue: deque) -> None:
        self.queue = queue
        self.layouts: dict[type, tuple[int, Any, struct.Struct] | None] = {}
        self.layout_lock = threading.Lock()

    @staticmethod
    def frame(direction: Direction, raw: bytes, t_ns: int) -> bytes:
        return _FRAME_REC.pack(_K_FRAME, _FRAME_HEAD.size + len(raw), direction is Direction.TX, t_ns) + raw

    @staticmethod
    def rejected(direction: Direction, data: bytes, t_ns: int, reason: str) -> bytes:
        text = reason.encode("utf-8", errors="replace")[:1000]
        head = _REJ_HEAD.pack(direction is Direction.TX, t_ns, len(text))
        return b"".join((_REC.pack(_K_REJECTED, len(head) + len(text) + len(data)), head, text, data))

    @staticmethod
    def log(level: int, text: str, t_ns: int) -> bytes:
        data = text.encode("utf-8", errors="replace")
        return _REC.pack(_K_LOG, _LOG_HEAD.size + len(data)) + _LOG_HEAD.pack(level, t_ns) + data

    @staticmethod
    def metadata(name: str, record: dict[str, str], t_ns: int, config_toml: str | None,
                 clock_span_ns: int) -> bytes:
        data = json.dumps({"name": name, "record": record, "t_ns": t_ns, "config_toml": config_toml,
                           "clock_span_ns": clock_span_ns}).encode()
        return _REC.pack(_K_METADATA, len(data)) + data

    @staticmethod
    def heartbeat(record: dict[str, Any], t_ns: int) -> bytes:
        data = json.dumps({"t_ns": t_ns, "record": record}).encode()
        return _REC.pack(_K_HEARTBEAT, len(data)) + data

    def _layout_for(self, diagnostics: object) -> tuple[int, Any, struct.Struct] | None:
        cls = type(diagnostics)
        entry = self.layouts.get(cls, False)
        if entry is not False:
            return entry  # type: ignore[return-value]
        with self.layout_lock:
            if cls in self.layouts:  # another thread made it meanwhile
                return self.layouts[cls]
            layout = _diag_layout(diagnostics)
            entry = None
            if layout is not None:
                layout_id = len([v for v in self.layouts.values() if v is not None]) + 1
                packer = _layout_struct(layout)
                # one compiled call per layout: the field names are a dataclass's identifiers
                args = ", ".join(f"d.{name}" if n <= 0 else f"*d.{name}" for name, n in layout)
                entry = (layout_id, eval(f"lambda d, _pack: _pack({args})"), packer)
                text = json.dumps({"type": class_spec(cls), "fields": layout}).encode()
                self.queue.append(_REC.pack(_K_LAYOUT, 2 + len(text)) + struct.pack("<H", layout_id) + text)
            self.layouts[cls] = entry
            return entry

    def step(self, record: StepRecord, t_ns: int) -> bytes:
        o = record.output
        diag = o.diagnostics
        tail = b""
        diag_id = 0
        if diag is not None:
            entry = self._layout_for(diag)
            packed = None
            if entry is not None:
                layout_id, pack_diag, packer = entry
                try:
                    packed = pack_diag(diag, packer.pack)  # a changed shape fails here: slow path
                    diag_id = layout_id
                except (TypeError, struct.error, AttributeError):
                    packed = None
            if packed is None:  # not a dataclass of numbers: JSON (slow path)
                cls = type(diag)
                type_name = None if isinstance(diag, Mapping) else class_spec(cls)
                packed = json.dumps({"type": type_name, "value": _jsonable(diag)}).encode()
                diag_id = _DIAG_JSON
            tail = packed
        head = _STEP_HEAD.pack(
            record.step,
            _PHASE_INDEX[record.phase],
            t_ns,
            record.state_received_ns,
            record.setpoint_sent_ns,
            record.compute_s,
            record.state_age_s,
            0,
            *_step_floats(record),
            int(o.limits),
            diag_id,
        )
        return _REC.pack(_K_STEP, len(head) + len(tail)) + head + tail


class _Decoder:
    """Writer-side unpacking of the binary records into the writer core."""

    def __init__(self, core: _WriterCore) -> None:
        self.core = core
        self.layouts: dict[int, tuple[str, Callable[[tuple[Any, ...]], dict[str, Any]]]] = {}
        self.structs: dict[int, struct.Struct] = {}
        self.closed_dropped: int | None = None
        self.bad_records = 0
        self.bad_first = ""

    def feed(self, buf: bytearray) -> int:
        """Process every complete record in ``buf``; returns the bytes consumed."""
        off = 0
        n = len(buf)
        head, frame_head = _REC.unpack_from, _FRAME_HEAD.unpack_from
        frame, frame_skip = self.core.frame, _REC.size + _FRAME_HEAD.size
        while n - off >= _REC.size:
            kind, length = head(buf, off)
            start = off + _REC.size
            end = start + length
            if end > n:
                break
            try:
                if kind == _K_FRAME:  # the common record, inline
                    d, t_ns = frame_head(buf, start)
                    off, start = end, off + frame_skip
                    frame("tx" if d else "rx", bytes(buf[start:end]), t_ns)
                    continue
                off = end
                self._record(kind, bytes(buf[start:end]))
            except OSError:
                raise
            except Exception as exc:  # one bad record must not cost the file
                self.bad_records += 1
                if not self.bad_first:
                    self.bad_first = f"{type(exc).__name__}: {exc}"
        return off

    def _record(self, kind: int, body: bytes) -> None:
        core = self.core  # (frames, the common record, are handled inline by feed)
        if kind == _K_STEP:
            self._step(body)
        elif kind == _K_LOG:
            level, t_ns = _LOG_HEAD.unpack_from(body)
            core.log(level, body[_LOG_HEAD.size :].decode("utf-8", errors="replace"), t_ns)
        elif kind == _K_REJECTED:
            d, t_ns, n = _REJ_HEAD.unpack_from(body)
            start = _REJ_HEAD.size
            reason = body[start : start + n].decode("utf-8", errors="replace")
            core.rejected("tx" if d else "rx", body[start + n :], t_ns, reason)
        elif kind == _K_LAYOUT:
            (layout_id,) = struct.unpack_from("<H", body)
            spec = json.loads(body[2:])
            layout = [(str(name), int(k)) for name, k in spec["fields"]]
            self.layouts[layout_id] = (spec["type"], _layout_builder(layout))
            self.structs[layout_id] = _layout_struct(layout)
        elif kind == _K_METADATA:
            spec = json.loads(body)
            core.metadata(str(spec["name"]), {str(k): str(v) for k, v in spec["record"].items()},
                          int(spec["t_ns"]), spec["config_toml"], int(spec["clock_span_ns"]))
        elif kind == _K_HEARTBEAT:
            spec = json.loads(body)
            core.heartbeat(spec["record"], int(spec["t_ns"]))
        elif kind == _K_CLOSE:
            (self.closed_dropped,) = struct.unpack_from("<q", body)

    def _step(self, body: bytes) -> None:
        v = _STEP_HEAD.unpack_from(body)
        step, phase_i, t_ns, rx_ns, tx_ns, compute_s, age_s = v[:7]
        f = v[8:44]
        limits, diag_id = v[44], v[45]
        diag: dict[str, Any] | None = None
        diag_type: str | None = None
        finite = False  # unknown: checked while encoding
        if diag_id == _DIAG_JSON:
            spec = json.loads(body[_STEP_HEAD.size :])
            diag, diag_type = spec["value"], spec["type"]
            if not isinstance(diag, dict):
                diag = {"value": diag}
        elif diag_id:
            diag_type, build = self.layouts[diag_id]
            values = self.structs[diag_id].unpack_from(body, _STEP_HEAD.size)
            diag = build(values)
            finite = math.isfinite(sum(f) + sum(values) + compute_s + age_s + (f[1] - f[14]))
        else:
            finite = math.isfinite(sum(f) + compute_s + age_s + (f[1] - f[14]))
        # (the error terms can overflow where their operands do not)
        finite = finite and math.isfinite((f[2] - f[15]) + (f[3] - f[16]) + (f[9] - f[29]))
        tree = _step_tree(
            step, _PHASE_VALUES[phase_i], f, limits, diag, diag_type, rx_ns, tx_ns, compute_s, age_s
        )
        self.core.step_tree(tree, f, t_ns, finite)


def _writer_process_main(
    read_fd: int, wake_fd: int, status_fd: int, core: _WriterCore, keep_fds: tuple[int, ...]
) -> None:
    """The forked writer: read records until close or EOF, finish the file, report, exit.

    It works in batches: it drains the pipe, writes what it read, then naps for
    ``writer_batch_s`` (the data waits in the kernel's pipe buffer meanwhile, safe from the
    recording process's death). A few long bursts disturb a CPU-bound control loop on the
    other core far less than many short ones. The recording process wakes it through
    ``wake_fd`` to close (or by dying: EOF), and it does not nap while the pipe is more
    than half full.
    """
    # Ctrl-C, a terminal hang-up or a group SIGTERM reach the whole process group: the
    # writer ignores them and finishes the file on close() or when its pipe ends
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, signal.SIG_IGN)
    with contextlib.suppress(OSError):  # the control loop (and a lockstep vehicle) come first:
        os.nice(WRITER_NICE)  # the writer uses the idle time, catching up after the run if need be
    null = os.open(os.devnull, os.O_RDWR)  # never hold the caller's stdio (a parent's pipes)
    for fd in (0, 1, 2):
        with contextlib.suppress(OSError):
            os.dup2(null, fd)
    keep_fds = (*keep_fds, null)
    for fd in _open_fds():
        if fd > 2 and fd not in keep_fds:
            with contextlib.suppress(OSError):
                os.close(fd)
    core.start_live()
    capacity = _pipe_capacity(read_fd)
    os.set_blocking(read_fd, False)
    decoder = _Decoder(core)
    buf = bytearray()
    ended = "closed"
    error = ""
    report: dict[str, Any] = {}
    opt = core.opt
    closing = False  # woken to close, or the recording process is gone: no more naps
    try:
        while decoder.closed_dropped is None:
            got = 0
            eof = False
            while decoder.closed_dropped is None and got < capacity:  # drain (a pipe's worth: then flush)
                try:
                    data = os.read(read_fd, 1 << 20)
                except BlockingIOError:
                    break
                if not data:
                    eof = True
                    break
                got += len(data)
                buf += data
                used = decoder.feed(buf)
                if used:
                    del buf[:used]
            core.maybe_flush()
            if eof:
                ended = "the recording process ended without close() (file finished by the writer)"
                break
            if decoder.closed_dropped is not None or got > capacity // 2:
                continue  # done, or behind: no nap
            nap = 1.0
            if core.dirty:
                nap = max(0.0, opt.flush_interval_s - (time.monotonic() - core.last_flush))
            if closing:
                select.select([read_fd], [], [], nap)
                continue
            nap = min(nap, opt.writer_batch_s)
            woken, _, _ = select.select([wake_fd], [], [], nap) if nap > 0 else ([], [], [])
            if woken:
                with contextlib.suppress(OSError):
                    os.read(wake_fd, 64)
                closing = True
        report = core.finish(decoder.closed_dropped, ended)
        report["finished"] = True
        report["bad_records"] = decoder.bad_records
        report["bad_first"] = decoder.bad_first
    except BaseException as exc:  # disk full, I/O error: report it
        error = f"{type(exc).__name__}: {exc}"
        report = {**core.report(), "finished": False}
    with contextlib.suppress(Exception):
        core.stream.close()
    report["error"] = error
    with contextlib.suppress(OSError):
        os.write(status_fd, json.dumps(report).encode())
    os._exit(0)


def _pipe_capacity(fd: int) -> int:
    try:
        import fcntl

        return int(fcntl.fcntl(fd, fcntl.F_GETPIPE_SZ))
    except (OSError, AttributeError, ImportError):
        return 1 << 16  # POSIX minimum on Linux, and what macOS gives


def _open_fds() -> list[int]:
    try:
        return [int(name) for name in os.listdir("/proc/self/fd")]
    except OSError:
        return list(range(3, 256))


# --- the recorder -------------------------------------------------------------------


class Recorder:
    """Record MAVLink frames, control steps and log lines to one MCAP file.

    The caller's methods append to a queue. With ``writer="process"`` (the default where
    ``os.fork`` exists) the items are packed into compact binary records that a feeder
    thread pipes to a forked writer process, which does the JSON encoding and the MCAP
    writing in batches on another core: the control loop's process pays a few
    microseconds per item. If the recording process dies (even by SIGKILL) the writer
    still finishes the file; if both die, at most the last 0.85 s (see below) is lost.
    With ``writer="thread"`` the same work runs in a thread of the caller's process.

    Args:
        path: the MCAP file to create (must not exist; parent directories are created).
        metadata: the run's metadata (written first, as record ``run``).
        install_signal_handlers: finish the file on SIGINT/SIGTERM, then chain to the
            previous handlers (main thread only).
        flush_interval_s: close and write the open chunk this often [s].
        feed_interval_s: how often the feeder thread pipes the packed records to the
            writer process [s] (what a SIGKILL of the recording process can lose; at
            most ``flush_interval_s``).
        writer_batch_s: how long the writer process naps between batches [s] (the data
            waits in the pipe). If the recording process and its writer are both killed,
            at most ``feed_interval_s + writer_batch_s + flush_interval_s`` (0.85 s by
            default) is lost; the thread writer loses at most ``flush_interval_s``.
        max_queue: queue bound [items]; beyond it new items are dropped and counted (with
            the process writer, when the writer lags, records wait in the queue once the
            feeder holds 1 MiB for the pipe).
        foxglove_rate_hz: rate of ``/foxglove/tf`` and ``/foxglove/setpoint`` [Hz] (0: off).
        path_sample_hz: sampling of the flown / reference paths [Hz of vehicle time: a lockstep
            flight, faster than real time, still gets a pose every 1 / path_sample_hz s of flight].
        path_publish_interval_s: how often the paths are published [s].
        path_max_poses: most recent poses kept in a published path.
        writer: ``"process"``, ``"thread"`` or ``"auto"`` (process where fork exists).
        log_time: the clock of the MCAP log times: ``"host"``; ``"vehicle"``: the vehicle's
            clock (every received ATTITUDE's time_boot_ms and every step's state time are
            clock points, anchored to the host's clock at the first, so a lockstep flight
            plays at flight speed in Foxglove and PlotJuggler; publish times stay host
            times); ``"auto"`` (default): the vehicle's for a lockstep run (metadata
            ``extra.lockstep``), else the host's. Recorded in the ``clock`` metadata record.
        live: serve every message also over the Foxglove WebSocket protocol
            (:mod:`ucfas_mav.log.live`: a :class:`~ucfas_mav.log.live.LiveAddress` or
            ``"[HOST:]PORT"``; None: off). The server runs where the writer runs and gets
            each batch as the file does (the view lags by up to ``feed_interval_s +
            writer_batch_s``). What it did is in the summary's ``live``.

    Raises:
        RecorderError: the file exists or cannot be created, the live view cannot start
            (foxglove-sdk missing, address taken), or signal handlers were asked for
            outside the main thread.
    """

    def __init__(
        self,
        path: str | Path,
        metadata: RunMetadata | None = None,
        *,
        install_signal_handlers: bool = False,
        flush_interval_s: float = 0.5,
        feed_interval_s: float = 0.1,
        writer_batch_s: float = 0.25,
        max_queue: int = 200_000,
        foxglove_rate_hz: float = 50.0,
        path_sample_hz: float = 10.0,
        path_publish_interval_s: float = 1.0,
        path_max_poses: int = 3000,
        writer: str = "auto",
        log_time: str = "auto",
        live: live_view.LiveAddress | str | None = None,
    ) -> None:
        self.path = Path(path)
        self.metadata = metadata if metadata is not None else RunMetadata()
        self._log_time = log_time
        self._run_record = self.metadata.to_record()  # what the ``run`` records say so far
        if live is not None:
            try:
                live = live if isinstance(live, live_view.LiveAddress) else live_view.parse_live_address(live)
                live_view.check_live_available(live)
            except live_view.LiveViewError as exc:
                raise RecorderError(str(exc)) from None
        if writer not in ("auto", "process", "thread"):
            raise RecorderError(f"writer must be 'auto', 'process' or 'thread', got {writer!r}")
        if writer == "auto":
            writer = "process" if hasattr(os, "fork") and sys.platform.startswith("linux") else "thread"
        self.writer_kind = writer
        for name, value in (
            ("flush_interval_s", flush_interval_s),
            ("feed_interval_s", feed_interval_s),
            ("writer_batch_s", writer_batch_s),
        ):
            if not (isinstance(value, (int, float)) and 0.0 <= value <= 60.0):
                raise RecorderError(f"{name} must be a number of seconds in [0, 60], got {value!r}")
        self._options = _Options(
            flush_interval_s=float(flush_interval_s),
            feed_interval_s=float(feed_interval_s),
            writer_batch_s=float(writer_batch_s),
            fox_period_ns=int(1e9 / foxglove_rate_hz) if foxglove_rate_hz > 0 else 0,
            path_period_ns=int(1e9 / path_sample_hz) if path_sample_hz > 0 else 0,
            path_publish_ns=int(path_publish_interval_s * 1e9),
            path_max=int(path_max_poses),
            vehicle_clock_span_ns=_vehicle_clock_span_ns(self.metadata, log_time),
            live=live,
            live_name=f"ucfas-mav {self.metadata.vehicle or 'recorder'} ({self.metadata.side})",
        )
        self.log_time_clock = "vehicle" if self._options.vehicle_clock_span_ns else "host"
        self._max_queue = int(max_queue)
        self._queue: deque[tuple] = deque()
        self._dropped = 0
        self._malformed_count = 0
        self._malformed_first = ""
        self._closed = False
        self._failed = False
        self._error = ""
        self._close_lock = threading.RLock()  # re-entrant: a signal handler may close inside close()
        self._closing_thread: int | None = None
        self._deferred_signals: list[tuple[int, Any]] = []
        self._stop = threading.Event()
        self._summary: RecorderSummary | None = None
        self._report: dict[str, Any] = {}
        self._pid = 0
        self._owner_pid = os.getpid()
        self._encoder: _Encoder | None = None

        if install_signal_handlers and threading.current_thread() is not threading.main_thread():
            raise RecorderError("signal handlers can only be installed from the main thread")
        parent = self.path.parent
        try:
            parent.mkdir(parents=True, exist_ok=True)
        except FileExistsError:  # exist_ok covers directories only: something else has the name
            raise RecorderError(
                f"cannot create log directory {parent}: it exists and is not a directory"
            ) from None
        except OSError as exc:
            raise RecorderError(f"cannot create log directory {parent}: {exc.strerror or exc}") from exc
        try:
            stream = open(self.path, "xb")  # noqa: SIM115 - handed to the writer
        except FileExistsError:
            raise LogExistsError(f"log file already exists: {self.path}") from None
        except OSError as exc:
            raise RecorderError(f"cannot create log file {self.path}: {exc.strerror or exc}") from exc
        try:
            mcap_writer = Writer(stream, chunk_size=8 * 1024 * 1024, compression=CompressionType.ZSTD)
            mcap_writer.start(profile=PROFILE, library=f"ucfas-mav {self.metadata.versions.get('ucfas-mav')}")
            mcap_writer.add_metadata("run", self._run_record)
            clocks = {"log_time": self.log_time_clock, "publish_time": "host"}
            mcap_writer.add_metadata(CLOCK_METADATA, clocks)
            if self.metadata.config_toml is not None:
                t = self.metadata.start_time_ns
                mcap_writer.add_attachment(
                    t, t, "config.toml", "application/toml", self.metadata.config_toml.encode()
                )
            mcap_writer.flush()
        except Exception as exc:
            stream.close()
            raise RecorderError(f"cannot write log file {self.path}: {exc}") from exc
        self._stream = stream
        self._core = _WriterCore(mcap_writer, stream, self._options)

        if writer == "process":
            try:
                self._start_process()
            except OSError:  # no fork here (resource limits, sandbox): the thread writer
                self.writer_kind = writer = "thread"
        if writer == "thread":
            self._thread = threading.Thread(
                target=self._run_thread, name=f"recorder:{self.path.name}", daemon=True
            )
            self._thread.start()

        self._previous_handlers: dict[int, Any] = {}
        if install_signal_handlers:
            for signum in (signal.SIGINT, signal.SIGTERM):
                self._previous_handlers[signum] = signal.signal(signum, self._on_signal)
        atexit.register(self._atexit)

    def _start_process(self) -> None:
        read_fd, write_fd = os.pipe()
        with contextlib.suppress(OSError, AttributeError, ImportError):  # Linux: a 1 MiB pipe, so the
            import fcntl  # data waits in the kernel (surviving this process), not in the queue

            fcntl.fcntl(write_fd, fcntl.F_SETPIPE_SZ, 1 << 20)
        status_r, status_w = os.pipe()
        wake_r, wake_w = os.pipe()
        keep = (read_fd, wake_r, status_w, self._stream.fileno())
        try:
            pid = os.fork()
        except OSError:
            for fd in (read_fd, write_fd, status_r, status_w, wake_r, wake_w):
                os.close(fd)
            raise
        if pid == 0:  # the writer process
            try:
                for fd in (write_fd, status_r, wake_w):
                    os.close(fd)
                _writer_process_main(read_fd, wake_r, status_w, self._core, keep)
            finally:
                os._exit(1)
        for fd in (read_fd, status_w, wake_r):
            os.close(fd)
        self._stream.close()  # the writer process owns the file now
        self._pid = pid
        self._pipe_fd = write_fd
        self._wake_fd = wake_w
        self._status_fd = status_r
        self._encoder = _Encoder(self._queue)  # the callers put packed records (bytes) on the queue
        self._thread = threading.Thread(
            target=self._run_feeder, name=f"recorder:{self.path.name}", daemon=True
        )
        self._thread.start()

    # --- caller side (any thread, cheap, non-blocking) -----------------------------

    def frame(self, direction: Direction, raw: bytes, host_time_ns: int, msg: object | None = None) -> None:
        """Queue one MAVLink frame.

        Args:
            direction: RX (received by this host) or TX (sent by it).
            raw: the whole frame, byte-exact (header, payload, CRC, signature).
            host_time_ns: host wall time of the send/receive [ns since epoch] (log time).
            msg: the pymavlink message. Only its kind is used: a ``BAD_DATA`` message
                (bytes the parser rejected) goes to :meth:`rejected` with its reason; the
                decoded topic is always decoded from ``raw``, so it equals what a reader
                re-decodes.
        """
        if msg is not None and isinstance(msg, _BAD_DATA):
            self.rejected(direction, raw, host_time_ns, str(getattr(msg, "reason", "")))
            return
        if type(direction) is not Direction:
            try:
                direction = Direction(direction)
            except ValueError as exc:  # never raise into the control loop
                self._malformed(exc)
                return
        if type(raw) is not bytes:
            raw = bytes(raw)
        # No lock: one deque.append is atomic for threads and for signal handlers (a
        # SIGTERM handler closing the recorder must never wait for a lock this thread holds)
        if self._closed or len(self._queue) >= self._max_queue:
            self._drop()
            return
        if self._encoder is not None:  # process writer: pack here, a few microseconds
            try:
                self._queue.append(self._encoder.frame(direction, raw, host_time_ns))
            except Exception as exc:  # a malformed item (a float time...): never raised
                self._malformed(exc)
            return
        self._queue.append((_FRAME, direction, raw, host_time_ns))

    def rejected(self, direction: Direction, data: bytes, host_time_ns: int, reason: str) -> None:
        """Queue bytes the MAVLink parser rejected (bad CRC, bad signature, garbage) for
        ``/mavlink/rejected``: byte-exact, with the parser's reason; never decoded."""
        if type(direction) is not Direction:
            try:
                direction = Direction(direction)
            except ValueError as exc:
                self._malformed(exc)
                return
        self._submit((_REJECTED, direction, bytes(data), host_time_ns, str(reason)))

    def step(self, record: StepRecord) -> None:
        """Queue one control step (log time: ``setpoint_sent_ns``, else ``state_received_ns``)."""
        t = record.setpoint_sent_ns or record.state_received_ns or clock.host_time_ns()
        if self._closed or len(self._queue) >= self._max_queue:
            self._drop()
            return
        if self._encoder is not None:
            try:
                self._queue.append(self._encoder.step(record, t))
            except Exception as exc:
                self._malformed(exc)
            return
        self._queue.append((_STEP, record, t))

    def log(self, level: LogLevel | int | str, text: str, host_time_ns: int | None = None) -> None:
        """Queue a log line (``foxglove.Log``; level a LogLevel, 0-5, a Python logging level
        or a name such as ``"warning"``)."""
        t = clock.host_time_ns() if host_time_ns is None else host_time_ns
        try:
            item = (_LOG, _log_level(level), str(text), t)
        except Exception as exc:  # a level that is no level
            self._malformed(exc)
            return
        self._submit(item)

    def heartbeat(self, report: Any) -> None:
        """Queue a HEARTBEAT the bridge believed (a
        :class:`~ucfas_mav.mavlink.heartbeat_gate.HeartbeatReport`, or anything with its
        fields) for ``/ucfas/heartbeat_believed``, logged at the frame's ``rx_ns``."""
        try:
            record = {k: getattr(report, k) for k in HEARTBEAT_FIELDS}
            record["armed"] = bool(record["armed"])
            record["how"] = str(record["how"])
            for k in ("seq", "base_mode", "custom_mode", "system_status"):
                record[k] = int(record[k])
            t = int(report.rx_ns) or clock.host_time_ns()
        except Exception as exc:  # never raised into the caller's receive path
            self._malformed(exc)
            return
        self._submit((_HEARTBEAT, record, t))

    def update_metadata(self, metadata: RunMetadata) -> None:
        """Add what the run has learnt since the recorder opened (the vehicle after the
        handshake; the outcome, exit code and abort reason before :meth:`close`): a further
        ``run`` record with the keys of ``metadata`` that changed, in order with the frames and
        steps around it (a log cut short still holds every record written before the cut).
        ``metadata`` replaces :attr:`metadata`. With ``log_time="auto"`` a run that turns out to
        be lockstep (``extra.lockstep``) switches to vehicle log times here (messages logged
        before keep their host log times). The configuration TOML, if it is new, is attached. Never raises.
        """
        try:
            changes = metadata.record_changes(self._run_record)
            toml = metadata.config_toml if self.metadata.config_toml is None else None
            span = 0
            if self._log_time == "auto" and self.log_time_clock == "host":
                span = _vehicle_clock_span_ns(metadata, "auto")
            if not changes and toml is None and not span:
                self.metadata = metadata
                return
            if span:
                self.log_time_clock = "vehicle"
            self._run_record.update(changes)
            self.metadata = metadata
        except Exception as exc:
            self._malformed(exc)
            return
        self._submit((_METADATA, "run", changes, clock.host_time_ns(), toml, span))

    def rename_for_vehicle(self, vehicle: str) -> Path:
        """Give an open log named by :func:`default_log_path` the name it would have for
        ``vehicle`` (same time stamp), never replacing another file; returns the path (the
        old one if the log is not so named, or on a file system without hard links). The
        writer keeps its open file: recording goes on uninterrupted."""
        match = _STAMPED_NAME.match(self.path.name)
        if match is None or self._closed:
            return self.path
        stamp = match.group(1)
        if re.fullmatch(rf"{stamp}_{re.escape(_safe_vehicle(vehicle))}(-\d+)?\.mcap", self.path.name):
            return self.path  # already this vehicle's name
        for _attempt in range(1000):
            new = default_log_path(self.path.parent, vehicle, stamp)
            try:
                os.link(self.path, new)  # fails if the name was taken meanwhile: no clobbering
            except FileExistsError:
                continue
            except OSError:
                return self.path
            os.unlink(self.path)
            self.path = new
            return new
        return self.path

    def _submit(self, item: tuple, *, force: bool = False) -> None:
        """Queue an item of the cold paths (the hot ``frame``/``step`` inline the same);
        ``force``: past a full queue."""
        if self._closed or (len(self._queue) >= self._max_queue and not force):
            self._drop()
            return
        if self._encoder is not None:
            try:
                encode = {_LOG: self._encoder.log, _REJECTED: self._encoder.rejected,
                          _METADATA: self._encoder.metadata, _HEARTBEAT: self._encoder.heartbeat}[item[0]]
                self._queue.append(encode(*item[1:]))
            except Exception as exc:
                self._malformed(exc)
            return
        self._queue.append(item)

    def _drop(self) -> None:
        # No lock: a SIGTERM handler may close the recorder in the middle of a drop. The
        # increment is one step under the GIL (no thread switch or signal inside it).
        self._dropped += 1

    def _malformed(self, exc: Exception) -> None:
        self._drop()
        self._malformed_count += 1
        if not self._malformed_first:
            self._malformed_first = f"{type(exc).__name__}: {exc}"

    @property
    def dropped(self) -> int:
        """Items dropped so far (queue full, closed, or writer failed)."""
        return self._dropped

    @property
    def queued(self) -> int:
        """Items queued for the writer (thread) or the feeder (process writer)."""
        return len(self._queue)

    def close(self, timeout_s: float = 120.0) -> RecorderSummary:
        """Write everything queued, finish the file and return the summary (idempotent).

        Waits up to ``timeout_s`` for the writer to drain a backlog (a writer process still
        busy then is killed and the file left for ``ucfas-mav log recover``). A SIGINT or
        SIGTERM arriving meanwhile (a second Ctrl-C while the log is being finished) is
        acted on once the file is finished.
        """
        with self._close_lock:
            outer = self._closing_thread is None
            self._closing_thread = threading.get_ident()
            try:
                summary = self._close(timeout_s)
            finally:
                if outer:
                    self._closing_thread = None
        if outer:
            deferred, self._deferred_signals = self._deferred_signals, []
            for signum, frame_ in deferred:
                self._chain_signal(signum, frame_)
        return summary

    def _close(self, timeout_s: float) -> RecorderSummary:
        with self._close_lock:
            if self._summary is not None:
                return self._summary
            if os.getpid() != self._owner_pid:  # a forked copy of the recording process:
                self._closed = True  # the recording belongs to the original process
                return RecorderSummary(self.path, {}, 0, 0, "not the recording process", 0.0, False)
            if self._run_record.get("outcome") == INCOMPLETE_OUTCOME:
                # Closed, yet the run gave no outcome (a simulation, the vehicle's recording):
                # the placeholder goes, the log reads "" as before; past a full queue too.
                self._run_record["outcome"] = ""
                self._submit((_METADATA, "run", {"outcome": ""}, time.time_ns(), None, 0), force=True)
            self._closed = True  # an item racing with this is discarded below, counted as dropped
            self._stop.set()
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                self._error = self._error or f"writer did not finish within {timeout_s} s"
            else:
                self._discard_queue()  # appended by another thread while closing: counted as dropped
            if self.writer_kind == "process":
                self._collect_process(timeout_s)
            self._restore_signal_handlers()
            with contextlib.suppress(Exception):
                atexit.unregister(self._atexit)
            report = self._report
            first = report.get("first_ns")
            last = report.get("last_ns") or 0
            self._summary = RecorderSummary(
                path=self.path,
                messages=dict(report.get("messages") or {}),
                dropped=self._dropped,
                undecodable_frames=int(report.get("undecodable") or 0),
                error=self._error or str(report.get("error") or ""),
                duration_s=(last - (first if first is not None else last)) * 1e-9,
                finished=bool(report.get("finished")) and not self._thread.is_alive(),
                malformed_items=self._malformed_count + int(report.get("bad_records") or 0),
                malformed_first=self._malformed_first or str(report.get("bad_first") or ""),
                live=live_view.LiveStats(**report["live"]) if report.get("live") else None,
            )
            return self._summary

    def _collect_process(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        data = b""
        while time.monotonic() < deadline:
            ready, _, _ = select.select([self._status_fd], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                break
            chunk = os.read(self._status_fd, 1 << 16)
            if not chunk:
                break
            data += chunk
        with contextlib.suppress(OSError):
            os.close(self._status_fd)
        try:
            self._report = json.loads(data) if data else {}
        except ValueError:
            self._report = {}
        if not self._report:
            self._error = self._error or "the writer process ended without a report"
        while time.monotonic() < deadline:
            pid, _status = os.waitpid(self._pid, os.WNOHANG)
            if pid:
                return
            time.sleep(0.01)
        with contextlib.suppress(OSError):
            os.kill(self._pid, signal.SIGKILL)
            os.waitpid(self._pid, 0)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- shutdown paths -------------------------------------------------------------

    def _atexit(self) -> None:
        with contextlib.suppress(Exception):
            self.close()

    def _on_signal(self, signum: int, frame_: Any) -> None:
        if self._closing_thread == threading.get_ident():  # interrupted close() in this thread:
            self._deferred_signals.append((signum, frame_))  # it finishes the file, then acts
            return
        self.close()
        self._chain_signal(signum, frame_)

    def _chain_signal(self, signum: int, frame_: Any) -> None:
        previous = self._previous_handlers.get(signum, signal.SIG_DFL)
        if callable(previous):
            previous(signum, frame_)
        elif previous == signal.SIG_DFL:
            signal.signal(signum, signal.SIG_DFL)
            os.kill(os.getpid(), signum)
        # SIG_IGN: nothing more

    def _restore_signal_handlers(self) -> None:
        if not self._previous_handlers or threading.current_thread() is not threading.main_thread():
            return
        for signum, previous in self._previous_handlers.items():
            with contextlib.suppress(Exception):
                if signal.getsignal(signum) == self._on_signal:
                    signal.signal(signum, previous if previous is not None else signal.SIG_DFL)

    def _discard_queue(self) -> None:
        queue = self._queue
        while queue:
            queue.popleft()
            self._drop()

    # --- the feeder thread (process writer) -------------------------------------------

    def _run_feeder(self) -> None:
        """Take the records the callers packed and pipe them to the writer process.

        Every ``feed_interval_s`` it takes the queued records (each ``popleft`` atomic: no
        lock is shared with the callers) and writes them to a non-blocking pipe; when the
        writer lags (it runs at a lower priority) up to 1 MiB wait here and the rest in the
        queue (bounded by ``max_queue``: beyond it the callers drop and count).
        """
        pending = bytearray()
        queue = self._queue
        popleft = queue.popleft
        fd = self._pipe_fd
        os.set_blocking(fd, False)
        opt = self._options  # frequent flushes asked for: feed as often
        feed_s = max(0.001, min(opt.feed_interval_s, opt.flush_interval_s))
        try:
            while True:
                stopping = self._stop.is_set()
                if queue and len(pending) < _FEED_CHUNK:
                    taken = []
                    for _ in range(len(queue)):
                        taken.append(popleft())
                    pending += b"".join(taken)
                if pending:
                    try:
                        written = os.write(fd, memoryview(pending)[: 1 << 20])
                        del pending[:written]
                    except BlockingIOError:
                        written = 0
                    if pending and not written:
                        select.select([], [fd], [], 0.02)  # the writer lags: wait for room
                    continue
                if stopping:  # the flag was set before the last take: nothing can follow it
                    break
                self._stop.wait(feed_s)  # each wake-up costs the loop a GIL hand-over
            close = struct.pack("<q", self._dropped)
            os.set_blocking(fd, True)
            self._write_all(fd, bytearray(_REC.pack(_K_CLOSE, len(close)) + close))
            with contextlib.suppress(OSError):
                os.write(self._wake_fd, b"c")  # the writer may be napping: close now
        except Exception as exc:  # the writer process died: nothing more can be recorded
            self._failed = True
            self._closed = True
            self._error = f"writer process gone ({type(exc).__name__}: {exc})"
        finally:
            for own in (fd, self._wake_fd):
                with contextlib.suppress(OSError):
                    os.close(own)

    @staticmethod
    def _write_all(fd: int, buf: bytearray) -> None:
        view = memoryview(buf)
        while view:
            n = os.write(fd, view)
            view = view[n:]

    # --- the writer thread (thread writer) ---------------------------------------------

    def _run_thread(self) -> None:
        queue = self._queue
        popleft = queue.popleft
        core = self._core
        core.start_live()
        try:
            while True:
                if not queue:
                    if self._stop.is_set() and not queue:  # re-checked: see _run_feeder
                        break
                    core.maybe_flush()
                    if not queue:
                        self._stop.wait(0.005)
                    continue
                for _ in range(64):
                    try:
                        item = popleft()
                    except IndexError:
                        break
                    kind = item[0]
                    try:
                        if kind == _FRAME:
                            core.frame(item[1].value, item[2], int(item[3]))
                        elif kind == _STEP:
                            core.step(item[1], int(item[2]))
                        elif kind == _REJECTED:
                            core.rejected(item[1].value, item[2], int(item[3]), item[4])
                        elif kind == _METADATA:
                            core.metadata(*item[1:])
                        elif kind == _HEARTBEAT:
                            core.heartbeat(item[1], int(item[2]))
                        else:
                            core.log(item[1], item[2], int(item[3]))
                    except OSError:
                        raise
                    except Exception as exc:  # a malformed item: dropped and counted
                        self._malformed(exc)
                core.maybe_flush()
                time.sleep(0)  # let the control loop have the GIL between batches
            self._report = {**core.finish(self._dropped, "closed"), "finished": True}
        except Exception as exc:  # disk full, I/O error: stop writing, count the rest as dropped
            self._failed = True
            self._closed = True
            self._error = f"{type(exc).__name__}: {exc}"
            self._report = {**core.report(), "finished": False}
            self._discard_queue()
        finally:
            with contextlib.suppress(Exception):
                self._stream.close()


class RecorderLogHandler(GuardedHandler):
    """The package's log records into a recorder's ``/foxglove/log``: each record's level
    (Python's levels, mapped as :meth:`Recorder.log` maps them) and its message text, at
    the host time it is handled; the record's logger name, file and line are not logged
    (``name`` stays ``ucfas-mav``, as in every log). Attached for a flight session
    (:meth:`ucfas_mav.flight.session.FlightSession.record`)."""

    def __init__(self, recorder: Recorder, level: int = logging.NOTSET) -> None:
        super().__init__(level)
        self.recorder = recorder

    def write(self, record: logging.LogRecord) -> None:
        self.recorder.log(record.levelno, record.getMessage())
