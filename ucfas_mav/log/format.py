"""The log format: topic names, the frame-direction and log-level vocabulary, the run
metadata record, and the ``/ucfas/step`` codec (:class:`~ucfas_mav.core.types.StepRecord` <->
JSON tree). Writers (:mod:`ucfas_mav.log.recorder`) and readers (:mod:`ucfas_mav.log.reader`,
:mod:`ucfas_mav.log.tools`, :mod:`ucfas_mav.log.replay`, the analysis) share this module; none
of them defines the format again.
"""

from __future__ import annotations

import dataclasses
import enum
import importlib
import json
import math
import sys
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from importlib import metadata as importlib_metadata
from pathlib import Path
from typing import Any

from ucfas_mav.core import frames
from ucfas_mav.core.class_spec import class_spec
from ucfas_mav.core.types import (
    Command,
    ControlOutput,
    Direction,
    FlightPhase,
    Limit,
    ReferenceSample,
    StepRecord,
    VehicleState,
)
from ucfas_mav.log import schemas

__all__ = [
    "BODY_FRAME",
    "CLOCK_METADATA",
    "OTHER_SYSTEM_PREFIX",
    "PROFILE",
    "TOPIC_LOG",
    "TOPIC_PATH_FLOWN",
    "TOPIC_PATH_REFERENCE",
    "TOPIC_RAW",
    "TOPIC_REJECTED",
    "TOPIC_SETPOINT",
    "TOPIC_STEP",
    "TOPIC_TF",
    "WORLD_FRAME",
    "Direction",
    "LogLevel",
    "RunMetadata",
    "collect_versions",
    "decoded_topic",
    "limit_names",
    "log_time_clock",
    "other_system_topic",
    "step_from_dict",
    "step_to_dict",
]

PROFILE = "ucfas-mav"

TOPIC_RAW = "/mavlink/raw"
TOPIC_STEP = "/ucfas/step"
TOPIC_TF = "/foxglove/tf"
TOPIC_SETPOINT = "/foxglove/setpoint"
TOPIC_PATH_FLOWN = "/foxglove/path_flown"
TOPIC_PATH_REFERENCE = "/foxglove/path_reference"
TOPIC_LOG = "/foxglove/log"
TOPIC_REJECTED = "/mavlink/rejected"
#: The vehicle's HEARTBEATs the bridge believed (the heartbeat gate's verdicts): each names
#: its frame by sequence number and publish time (= its receive time); a HEARTBEAT of the
#: vehicle's ids without one here was refused. Absent from logs written before it existed.
TOPIC_HEARTBEAT_BELIEVED = "/ucfas/heartbeat_believed"
WORLD_FRAME = "enu"
#: MCAP metadata record naming the clocks: ``{"log_time": "vehicle" | "host", "publish_time": "host"}``.
#: Lockstep logs put log time on the vehicle's clock (anchored to the host's at the first state),
#: so Foxglove and PlotJuggler play them at flight speed; publish time is always the host's
#: send/receive time. Logs without the record have host log times.
CLOCK_METADATA = "clock"


def log_time_clock(metadata: dict[str, dict[str, str]]) -> str:
    """The clock of a log's log times, from its metadata records by name: "vehicle" or "host"."""
    return "vehicle" if metadata.get(CLOCK_METADATA, {}).get("log_time") == "vehicle" else "host"


def decoded_topic(direction: Direction, message_name: str) -> str:
    """The topic of a decoded MAVLink message: ``/mavlink/rx/<NAME>`` or ``/mavlink/tx/<NAME>``."""
    return f"/mavlink/{direction.value}/{message_name}"


#: Prefix of the decoded topics of a system that is neither the vehicle nor a ground station
#: (``/mavlink/sys<ID>/<NAME>``: a telemetry radio in an imported tlog); its raw frames are
#: on :data:`TOPIC_RAW` as received (``rx``).
OTHER_SYSTEM_PREFIX = "/mavlink/sys"


def other_system_topic(side: str, message_name: str) -> str:
    """The decoded topic of another system's message: ``side`` is ``"sys<ID>"``."""
    return f"/mavlink/{side}/{message_name}"
BODY_FRAME = "base_link"


class LogLevel(enum.IntEnum):
    """Levels of ``foxglove.Log``."""

    UNKNOWN = 0
    DEBUG = 1
    INFO = 2
    WARNING = 3
    ERROR = 4
    FATAL = 5


def _log_level(level: LogLevel | int | str) -> int:
    if isinstance(level, str):
        name = level.strip().upper()
        name = {"WARN": "WARNING", "CRITICAL": "FATAL"}.get(name, name)
        try:
            return int(LogLevel[name])
        except KeyError:
            return int(LogLevel.UNKNOWN)
    level = int(level)
    if level >= 10:  # Python logging levels 10..50
        return max(1, min(5, level // 10))
    return level if 0 <= level <= 5 else int(LogLevel.UNKNOWN)


# --- run metadata -------------------------------------------------------------------


def _package_version(name: str) -> str:
    try:
        return importlib_metadata.version(name)
    except importlib_metadata.PackageNotFoundError:
        return "unknown"


def collect_versions() -> dict[str, str]:
    """Versions of Python and of the packages a log depends on."""
    from ucfas_mav import __version__
    return {
        "python": sys.version.split()[0],
        "ucfas-mav": __version__,
        "pymavlink": _package_version("pymavlink"),
        "numpy": _package_version("numpy"),
        "mcap": _package_version("mcap"),
        "zstandard": _package_version("zstandard"),
        "orjson": _package_version("orjson"),
    }


def _json_keys() -> tuple[str, ...]:
    return (
        "trajectory", "controller_config", "vehicle_params", "vehicle_identity", "command_line", "versions",
        "counters", "extra",
    )


#: The ``outcome`` of every ``run`` record a recorder writes before the run has one: a log
#: whose run was killed (no final record) says so instead of nothing.
INCOMPLETE_OUTCOME = "incomplete: no final record"


@dataclass
class RunMetadata:
    """What a run was (MCAP metadata record ``run``; every value a string, JSON for trees).

    A recorder writes ``run`` when it opens, with what is known then, and again whenever it
    learns more (the vehicle after the handshake, the outcome at the end), each further record
    with the keys that changed. Readers merge the records of a name in file order (a later key
    replaces an earlier one); a log with one ``run`` record reads as before.

    Attributes:
        vehicle: vehicle name used in the file name (e.g. ``sim``, ``px4``).
        side: who recorded: ``"bridge"`` (the offboard controller: vehicle frames are RX)
            or ``"vehicle"`` (``sim-vehicle --record``: vehicle frames are TX).
        connection: MAVLink connection string (e.g. ``udpin:0.0.0.0:14540``).
        autopilot: detected autopilot (``bundled``, ``px4``, ``ardupilot``, ...).
        output_mode: setpoint kind (``thrust-torque``, ``rates-thrust``).
        rate_hz: control rate [Hz], or None.
        trajectory: trajectory spec (name and options), or None.
        seed: random seed, or None.
        controller_class: ``module:QualName`` of the controller, for replay.
        controller_config: the controller's ``to_config()`` (JSON-safe dict), or None.
        vehicle_params: vehicle parameters (``VehicleParams.to_dict()``), or None.
        command_line: the process's argv.
        config_toml: the configuration file's text (written as attachment ``config.toml``).
        extra: further string key/values.
        versions: Python and package versions (filled in automatically).
        start_time_ns: host time the recording started [ns since epoch].
        vehicle_identity: what the vehicle said about itself (ids, MAV_AUTOPILOT, MAV_TYPE,
            AUTOPILOT_VERSION's vendor, product, flight software version and capabilities),
            or None before the handshake.
        exit_code: the run's exit code (0 complete, 1 handshake refused, 3 aborted, 130
            interrupted), or None while it runs (a log without it was never closed by its run).
        outcome: the run's last message to the user (``flight complete``, the abort's reason...);
            written as :data:`INCOMPLETE_OUTCOME` until the run has an exit code or an outcome;
            "" when the run gave none (a recorder closed without one clears the placeholder;
            logs written before the placeholder existed read the same).
        abort_reason: why supervision or a failure ended the flight ("" if it did not).
        counters: the flight's link and setpoint counters, or None.
    """

    vehicle: str = "unknown"
    side: str = "bridge"
    connection: str = ""
    autopilot: str = ""
    output_mode: str = ""
    rate_hz: float | None = None
    trajectory: Mapping[str, Any] | None = None
    seed: int | None = None
    controller_class: str = ""
    controller_config: Mapping[str, Any] | None = None
    vehicle_params: Mapping[str, Any] | None = None
    command_line: list[str] = field(default_factory=lambda: list(sys.argv))
    config_toml: str | None = None
    extra: dict[str, str] = field(default_factory=dict)
    versions: dict[str, str] = field(default_factory=collect_versions)
    start_time_ns: int = field(default_factory=time.time_ns)
    vehicle_identity: Mapping[str, Any] | None = None
    exit_code: int | None = None
    outcome: str = ""
    abort_reason: str = ""
    counters: Mapping[str, Any] | None = None

    @property
    def ok(self) -> bool | None:
        """The run succeeded (exit code 0); None while it runs or when the log does not say."""
        return None if self.exit_code is None else self.exit_code == 0

    def to_record(self) -> dict[str, str]:
        """The ``run`` metadata record (str -> str; trees as exact JSON)."""
        out: dict[str, str] = {
            "vehicle": self.vehicle,
            "side": self.side,
            "connection": self.connection,
            "autopilot": self.autopilot,
            "output_mode": self.output_mode,
            "rate_hz": "" if self.rate_hz is None else repr(float(self.rate_hz)),
            "seed": "" if self.seed is None else str(int(self.seed)),
            "controller_class": self.controller_class,
            "start_time_ns": str(int(self.start_time_ns)),
            "config_toml_attached": "true" if self.config_toml is not None else "false",
        }
        if self.exit_code is not None:  # the outcome keys appear once the run has one
            out["exit_code"] = str(int(self.exit_code))
            out["ok"] = "true" if self.exit_code == 0 else "false"
        if self.outcome:
            out["outcome"] = self.outcome
        elif self.exit_code is None:
            out["outcome"] = INCOMPLETE_OUTCOME
        if self.abort_reason:
            out["abort_reason"] = self.abort_reason
        for key in _json_keys():
            value = getattr(self, key)
            if value is None and key in _LATER_KEYS:
                continue
            out[key] = "null" if value is None else schemas.dumps(_jsonable(value)).decode()
        return out

    def record_changes(self, previous: Mapping[str, str]) -> dict[str, str]:
        """The keys of :meth:`to_record` that are new or differ from ``previous`` (a record
        merged so far): what a further ``run`` record must carry."""
        return {k: v for k, v in self.to_record().items() if previous.get(k) != v}

    @classmethod
    def from_record(cls, record: Mapping[str, str], config_toml: str | None = None) -> RunMetadata:
        """Inverse of :meth:`to_record` (unknown keys are kept in ``extra``)."""
        data = dict(record)

        def tree(key: str) -> Any:
            text = data.pop(key, "null")
            try:
                return json.loads(text)
            except ValueError:
                return text

        trees = {key: tree(key) for key in _json_keys()}
        rate = data.pop("rate_hz", "")
        seed = data.pop("seed", "")
        start = data.pop("start_time_ns", "0")
        data.pop("config_toml_attached", None)
        data.pop("ok", None)  # derived from exit_code
        exit_code = data.pop("exit_code", "")
        extra = dict(trees["extra"] or {})
        known = {
            "vehicle", "side", "connection", "autopilot", "output_mode", "controller_class", "outcome",
            "abort_reason",
        }
        for key in list(data):
            if key not in known:
                extra[key] = data.pop(key)
        return cls(
            vehicle=data.get("vehicle", "unknown"),
            side=data.get("side", "bridge"),
            connection=data.get("connection", ""),
            autopilot=data.get("autopilot", ""),
            output_mode=data.get("output_mode", ""),
            rate_hz=float(rate) if rate else None,
            trajectory=trees["trajectory"],
            seed=int(seed) if seed else None,
            controller_class=data.get("controller_class", ""),
            controller_config=trees["controller_config"],
            vehicle_params=trees["vehicle_params"],
            command_line=list(trees["command_line"] or []),
            config_toml=config_toml,
            extra={str(k): str(v) for k, v in extra.items()},
            versions={str(k): str(v) for k, v in (trees["versions"] or {}).items()},
            start_time_ns=int(start) if start.isdigit() else 0,
            vehicle_identity=trees["vehicle_identity"],
            exit_code=int(exit_code) if exit_code.lstrip("-").isdigit() else None,
            outcome=data.get("outcome", ""),
            abort_reason=data.get("abort_reason", ""),
            counters=trees["counters"],
        )


#: Keys a ``run`` record leaves out until the run knows them (records written before they
#: existed read the same).
_LATER_KEYS = frozenset({"vehicle_identity", "counters"})


# --- StepRecord <-> JSON ------------------------------------------------------------


def _jsonable(value: Any) -> Any:
    """Plain JSON tree of a value (dataclass, mapping, sequence, numpy, enum, scalar)."""
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, enum.Enum):
        return value.value if isinstance(value.value, (int, float, str)) else value.name
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _jsonable(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    tolist = getattr(value, "tolist", None)  # numpy arrays and scalars
    if callable(tolist):
        return _jsonable(tolist())
    if isinstance(value, Path):
        return str(value)
    return repr(value)


@lru_cache(maxsize=1024)
def limit_names(limits: int) -> tuple[str, ...]:
    """Names of the :class:`ucfas_mav.core.types.Limit` flags set in ``limits``."""
    return tuple(flag.name for flag in Limit if flag.value and (limits & flag.value) == flag.value)


def _wrap_pi(angle: float) -> float:
    return frames.wrap_pi(angle) if math.isfinite(angle) else angle


def step_to_dict(record: StepRecord) -> dict[str, Any]:
    """The ``/ucfas/step`` JSON tree of one step (floats exact; NaN left for ``schemas.dumps``).

    ``error`` is state minus reference: ``position_ned_m`` [m] and ``yaw_rad`` wrapped to
    [-pi, pi) [rad].
    """
    diagnostics = record.output.diagnostics
    if diagnostics is None:
        return _step_dict(record, None, None)
    diag_json = _jsonable(diagnostics)
    if not isinstance(diag_json, dict):
        diag_json = {"value": diag_json}
    cls = type(diagnostics)
    diag_type = None if isinstance(diagnostics, Mapping) else class_spec(cls)
    return _step_dict(record, diag_json, diag_type)


def _step_dict(record: StepRecord, diag_json: dict[str, Any] | None, diag_type: str | None) -> dict[str, Any]:
    return _step_tree(
        record.step,
        record.phase.value,
        _step_floats(record),
        int(record.output.limits),
        diag_json,
        diag_type,
        record.state_received_ns,
        record.setpoint_sent_ns,
        record.compute_s,
        record.state_age_s,
    )


def _step_floats(record: StepRecord) -> tuple[float, ...]:
    """The 36 numbers of a step: state (13), reference (19), command (4), in this order."""
    s, r, c = record.state, record.reference, record.output.command
    return (
        s.time_s,
        *s.position_ned_m,
        *s.velocity_ned_mps,
        *s.euler_rad,
        *s.rates_frd_radps,
        r.time_s,
        *r.position_ned_m,
        *r.velocity_ned_mps,
        *r.acceleration_ned_mps2,
        *r.jerk_ned_mps3,
        *r.snap_ned_mps4,
        r.yaw_rad,
        r.yaw_rate_radps,
        r.yaw_accel_radps2,
        c.thrust_n,
        *c.torque_frd_nm,
    )


def _step_tree(
    step: int,
    phase: str,
    f: tuple[float, ...],
    limits: int,
    diag_json: dict[str, Any] | None,
    diag_type: str | None,
    state_received_ns: int,
    setpoint_sent_ns: int,
    compute_s: float,
    state_age_s: float,
) -> dict[str, Any]:
    """The ``/ucfas/step`` tree from :func:`_step_floats`' numbers (built straight from them:
    the writer process never rebuilds the dataclasses)."""
    return {
        "step": step,
        "phase": phase,
        "time_s": f[0],
        "state": {
            "time_s": f[0],
            "position_ned_m": f[1:4],
            "velocity_ned_mps": f[4:7],
            "euler_rad": f[7:10],
            "rates_frd_radps": f[10:13],
        },
        "reference": {
            "time_s": f[13],
            "position_ned_m": f[14:17],
            "velocity_ned_mps": f[17:20],
            "acceleration_ned_mps2": f[20:23],
            "jerk_ned_mps3": f[23:26],
            "snap_ned_mps4": f[26:29],
            "yaw_rad": f[29],
            "yaw_rate_radps": f[30],
            "yaw_accel_radps2": f[31],
        },
        "command": {"thrust_n": f[32], "torque_frd_nm": f[33:36]},
        "limits": limits,
        "limit_names": limit_names(limits),
        "diagnostics": diag_json,
        "diagnostics_type": diag_type,
        "error": {
            "position_ned_m": (f[1] - f[14], f[2] - f[15], f[3] - f[16]),
            "yaw_rad": _wrap_pi(f[9] - f[29]),
        },
        "timing": {
            "state_received_ns": state_received_ns,
            "setpoint_sent_ns": setpoint_sent_ns,
            "latency_s": (setpoint_sent_ns - state_received_ns) * 1e-9,
            "compute_s": compute_s,
            "state_age_s": state_age_s,
        },
    }


def _v3(values: Any) -> tuple[float, float, float]:
    a, b, c = values
    f = schemas.decode_float
    return (f(a), f(b), f(c))


def _from_json_tree(value: Any) -> Any:
    if isinstance(value, list):
        return tuple(_from_json_tree(v) for v in value)
    if isinstance(value, dict):
        return {k: _from_json_tree(v) for k, v in value.items()}
    if isinstance(value, str) and value in (schemas.NAN_STR, schemas.INF_STR, schemas.NEG_INF_STR):
        return schemas.decode_float(value)
    return value


_DIAGNOSTICS_MODULES = ("ucfas_mav.", "sim_vehicle.")


@lru_cache(maxsize=64)
def _diagnostics_class(type_name: str) -> type | None:
    module_name, _, qualname = type_name.partition(":")
    if not module_name.startswith(_DIAGNOSTICS_MODULES) or not qualname:
        return None  # never import arbitrary modules named in a log file
    try:
        obj: Any = importlib.import_module(module_name)
        for part in qualname.split("."):
            obj = getattr(obj, part)
    except (ImportError, AttributeError):
        return None
    return obj if isinstance(obj, type) and dataclasses.is_dataclass(obj) else None


def _diagnostics_from_json(tree: Any, type_name: str | None) -> object | None:
    if tree is None:
        return None
    value = _from_json_tree(tree)
    if type_name:
        cls = _diagnostics_class(type_name)
        if cls is not None:
            names = {f.name for f in dataclasses.fields(cls) if f.init}
            try:
                return cls(**{k: v for k, v in value.items() if k in names})
            except (TypeError, ValueError):
                pass
    return value


def step_from_dict(data: Mapping[str, Any]) -> StepRecord:
    """Inverse of :func:`step_to_dict` (after a JSON round trip: exact for finite floats,
    non-finite ones from their strings).

    Diagnostics come back as their dataclass when its type is a ``ucfas_mav``/``sim_vehicle``
    dataclass that can be imported (lists become tuples), else as a dict.

    Raises:
        KeyError, ValueError, TypeError: ``data`` is not a step record.
    """
    f = schemas.decode_float
    st = data["state"]
    rf = data["reference"]
    cmd = data["command"]
    timing = data["timing"]
    state = VehicleState(
        time_s=f(st["time_s"]),
        position_ned_m=_v3(st["position_ned_m"]),
        velocity_ned_mps=_v3(st["velocity_ned_mps"]),
        euler_rad=_v3(st["euler_rad"]),
        rates_frd_radps=_v3(st["rates_frd_radps"]),
    )
    reference = ReferenceSample(
        time_s=f(rf["time_s"]),
        position_ned_m=_v3(rf["position_ned_m"]),
        velocity_ned_mps=_v3(rf["velocity_ned_mps"]),
        acceleration_ned_mps2=_v3(rf["acceleration_ned_mps2"]),
        jerk_ned_mps3=_v3(rf["jerk_ned_mps3"]),
        snap_ned_mps4=_v3(rf["snap_ned_mps4"]),
        yaw_rad=f(rf["yaw_rad"]),
        yaw_rate_radps=f(rf["yaw_rate_radps"]),
        yaw_accel_radps2=f(rf["yaw_accel_radps2"]),
    )
    output = ControlOutput(
        command=Command(thrust_n=f(cmd["thrust_n"]), torque_frd_nm=_v3(cmd["torque_frd_nm"])),
        limits=Limit(int(data["limits"])),
        diagnostics=_diagnostics_from_json(data.get("diagnostics"), data.get("diagnostics_type")),
    )
    return StepRecord(
        step=int(data["step"]),
        phase=FlightPhase(data["phase"]),
        state=state,
        reference=reference,
        output=output,
        state_received_ns=int(timing["state_received_ns"]),
        setpoint_sent_ns=int(timing["setpoint_sent_ns"]),
        compute_s=f(timing["compute_s"]),
        state_age_s=f(timing["state_age_s"]),
    )
