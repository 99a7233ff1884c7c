"""The autopilot's own log of a flight, as the series :mod:`ucfas_mav.analysis.vehicle_join`
joins with the bridge's record: the body-rate setpoint the autopilot used, its measured body
rates, its local position, all on the vehicle's clock (time since boot).

Formats and what is read (field names from the autopilots' sources):

* PX4 ULog (pyulog): ``vehicle_rates_setpoint`` ``roll/pitch/yaw`` [rad/s] and
  ``thrust_body[2]`` (the negative normalised collective thrust on a multicopter,
  ``msg/VehicleRatesSetpoint.msg``); ``vehicle_angular_velocity`` ``xyz`` [rad/s, FRD]
  (``msg/VehicleAngularVelocity.msg``); ``vehicle_local_position`` ``x/y/z`` [m, NED]
  (``msg/VehicleLocalPosition.msg``); ``timestamp`` [us since boot].
* ArduPilot DataFlash (pymavlink ``DFReader``): ``RATE`` ``RDes/PDes/YDes`` (desired) and
  ``R/P/Y`` (achieved) [deg/s] (``libraries/AC_AttitudeControl/LogStructure.h``), ``TimeUS``
  [us since boot]; no normalised thrust setpoint is logged there (thrust NaN), no local
  position read.
* MAVLink tlog (pymavlink) and MCAP (the bundled vehicle's ``sim-vehicle --record``, or a
  ``log import`` of any of the above): the autopilot's ATTITUDE_TARGET (``body_*_rate``
  [rad/s], ``thrust`` [0..1], ``time_boot_ms``), ATTITUDE (``roll/pitch/yawspeed``) and
  LOCAL_POSITION_NED; an imported ULog or DataFlash log is read from its ``/px4/...`` or
  ``/ardupilot/...`` topics as above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ucfas_mav.analysis.vehicle_join import SetpointSeries
from ucfas_mav.core.errors import UcfasError

__all__ = ["VehicleLog", "VehicleLogReadError", "read_vehicle_log"]

_DEG = math.pi / 180.0
_MAV_AUTOPILOT_INVALID = 8  # minimal.xml MAV_AUTOPILOT


class VehicleLogReadError(UcfasError):
    """The autopilot's log cannot be read or holds no body-rate setpoints."""


@dataclass(frozen=True)
class VehicleLog:
    """What the autopilot logged.

    Attributes:
        path: the log file.
        format: ``"ulog"``, ``"dataflash"``, ``"tlog"`` or ``"mcap"``.
        used_source: where the used setpoints came from (e.g. ``vehicle_rates_setpoint``).
        used: the body-rate setpoints the autopilot used (vehicle time [s], rad/s FRD, thrust 0..1).
        rate_time_s: vehicle time of the measured body rates (K,) [s].
        rates_frd_radps: measured body rates (K, 3) [rad/s], FRD.
        position_time_s: vehicle time of the local positions (P,) [s].
        position_ned_m: local position (P, 3) [m], NED.
    """

    path: Path
    format: str
    used_source: str
    used: SetpointSeries
    rate_time_s: np.ndarray
    rates_frd_radps: np.ndarray
    position_time_s: np.ndarray
    position_ned_m: np.ndarray


def _arr(rows: list[tuple], width: int) -> np.ndarray:
    return np.array(rows, dtype=float).reshape(-1, width)


def _sorted(t: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def _build(
    path: Path, fmt: str, source: str, used: np.ndarray, rates: np.ndarray, pos: np.ndarray
) -> VehicleLog:
    if used.shape[0] == 0:
        raise VehicleLogReadError(
            f"{path}: no body-rate setpoints the autopilot used ({source}) in this {fmt} log"
        )
    rt, rv = _sorted(rates[:, 0], rates[:, 1:4])
    pt, pv = _sorted(pos[:, 0], pos[:, 1:4])
    return VehicleLog(
        path=path, format=fmt, used_source=source,
        used=SetpointSeries.of(used[:, 0], used[:, 1:4], used[:, 4]),
        rate_time_s=rt, rates_frd_radps=rv, position_time_s=pt, position_ned_m=pv,
    )


def _read_ulog(path: Path) -> VehicleLog:
    from pyulog import ULog

    topics = ["vehicle_rates_setpoint", "vehicle_angular_velocity", "vehicle_local_position"]
    try:
        ulog = ULog(str(path), message_name_filter_list=topics, disable_str_exceptions=True)
    except Exception as exc:  # pyulog raises bare Exceptions for bad files
        raise VehicleLogReadError(f"{path}: not a readable ULog ({exc})") from None
    data = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}

    def cols(name: str, fields: list[str]) -> np.ndarray:
        d = data.get(name)
        if d is None or not all(f in d for f in fields):
            return np.zeros((0, len(fields) + 1))
        return np.column_stack([d["timestamp"] * 1e-6] + [np.asarray(d[f], dtype=float) for f in fields])

    used = cols("vehicle_rates_setpoint", ["roll", "pitch", "yaw", "thrust_body[2]"])
    used[:, 4] = -used[:, 4]
    rates = cols("vehicle_angular_velocity", ["xyz[0]", "xyz[1]", "xyz[2]"])
    pos = cols("vehicle_local_position", ["x", "y", "z"])
    return _build(path, "ulog", "vehicle_rates_setpoint", used, rates, pos)


def _read_dataflash(path: Path) -> VehicleLog:
    from pymavlink import DFReader

    try:
        reader = DFReader.DFReader_binary(str(path), zero_time_base=False)
    except (OSError, ValueError, IndexError, KeyError) as exc:
        raise VehicleLogReadError(f"{path}: not a readable DataFlash log ({exc})") from None
    used: list[tuple] = []
    rates: list[tuple] = []
    while True:
        try:
            m = reader.recv_match(type=["RATE"])
        except (ValueError, IndexError, KeyError):
            break  # a cut tail: what came before is kept
        if m is None:
            break
        t = m.TimeUS * 1e-6
        used.append((t, m.RDes * _DEG, m.PDes * _DEG, m.YDes * _DEG, math.nan))
        rates.append((t, m.R * _DEG, m.P * _DEG, m.Y * _DEG))
    return _build(path, "dataflash", "RATE", _arr(used, 5), _arr(rates, 4), np.zeros((0, 4)))


def _mavlink_rows(kind: str, m: dict) -> tuple | None:
    try:
        if kind == "ATTITUDE_TARGET":
            return (m["time_boot_ms"] * 1e-3, float(m["body_roll_rate"]), float(m["body_pitch_rate"]),
                    float(m["body_yaw_rate"]), float(m["thrust"]))
        if kind == "ATTITUDE":
            return (m["time_boot_ms"] * 1e-3, float(m["rollspeed"]), float(m["pitchspeed"]),
                    float(m["yawspeed"]))
        return (m["time_boot_ms"] * 1e-3, float(m["x"]), float(m["y"]), float(m["z"]))
    except (KeyError, TypeError, ValueError):
        return None


#: Message ids read from a tlog (common.xml): only these frames are decoded.
_TLOG_IDS = {0: "HEARTBEAT", 30: "ATTITUDE", 32: "LOCAL_POSITION_NED", 83: "ATTITUDE_TARGET"}


def _read_tlog(path: Path) -> VehicleLog:
    from pymavlink.dialects.v20 import common as mavlink2

    from ucfas_mav.log.vehicle_import import tlog_frames

    try:
        buf = path.read_bytes()
    except OSError as exc:
        raise VehicleLogReadError(f"{path}: cannot read: {exc.strerror or exc}") from None
    parser = mavlink2.MAVLink(None)
    rows: dict[str, list[tuple]] = {"ATTITUDE_TARGET": [], "ATTITUDE": [], "LOCAL_POSITION_NED": []}
    vehicle: int | None = None
    for stamp, start, end in tlog_frames(buf):
        if stamp < 0:
            continue
        v2 = buf[start] == 0xFD
        msgid = int.from_bytes(buf[start + 7:start + 10], "little") if v2 else buf[start + 5]
        kind = _TLOG_IDS.get(msgid)
        if kind is None:
            continue  # only the frames wanted are decoded: the rest costs a header read
        try:
            m = parser.decode(bytearray(buf[start:end]))
        except mavlink2.MAVError:
            continue  # a bad CRC: skipped, as the importer does
        if kind == "HEARTBEAT":
            if vehicle is None and m.autopilot != _MAV_AUTOPILOT_INVALID:
                vehicle = m.get_srcSystem()
            continue
        if vehicle is not None and m.get_srcSystem() != vehicle:
            continue
        row = _mavlink_rows(kind, m.to_dict())
        if row is not None:
            rows[kind].append(row)
    return _build(path, "tlog", "ATTITUDE_TARGET", _arr(rows["ATTITUDE_TARGET"], 5),
                  _arr(rows["ATTITUDE"], 4), _arr(rows["LOCAL_POSITION_NED"], 4))


def _read_mcap(path: Path) -> VehicleLog:
    from ucfas_mav.log.reader import LogError, open_log

    try:
        log = open_log(path)
    except LogError as exc:
        raise VehicleLogReadError(str(exc)) from None
    with log:
        topics = set(log.topics)
        if "/px4/vehicle_rates_setpoint" in topics:  # an imported ULog: log time = timestamp
            wanted = {
                "/px4/vehicle_rates_setpoint": ["roll", "pitch", "yaw", "thrust_body.2"],
                "/px4/vehicle_angular_velocity": ["xyz.0", "xyz.1", "xyz.2"],
                "/px4/vehicle_local_position": ["x", "y", "z"],
            }
            got: dict[str, list[tuple]] = {t: [] for t in wanted}
            for msg in log.iter_messages([t for t in wanted if t in topics]):
                m = msg.json()
                try:
                    values = [float(_pick(m, f)) for f in wanted[msg.topic]]
                except (KeyError, TypeError, ValueError, IndexError):
                    continue
                got[msg.topic].append((msg.log_time_ns * 1e-9, *values))
            used = _arr(got["/px4/vehicle_rates_setpoint"], 5)
            used[:, 4] = -used[:, 4]
            return _build(path, "mcap", "vehicle_rates_setpoint", used,
                          _arr(got["/px4/vehicle_angular_velocity"], 4),
                          _arr(got["/px4/vehicle_local_position"], 4))
        if "/ardupilot/RATE" in topics:  # an imported DataFlash log
            rows = []
            for msg in log.iter_messages(["/ardupilot/RATE"]):
                m = msg.json()
                try:
                    rows.append((m["TimeUS"] * 1e-6, *(float(m[f]) * _DEG for f in ("RDes", "PDes", "YDes")),
                                 math.nan, *(float(m[f]) * _DEG for f in ("R", "P", "Y"))))
                except (KeyError, TypeError, ValueError):
                    continue
            r = _arr(rows, 8)
            return _build(path, "mcap", "RATE", r[:, :5], r[:, [0, 5, 6, 7]], np.zeros((0, 4)))
        if any(t.startswith("/ardupilot/") for t in topics):
            raise VehicleLogReadError(f"{path}: no body-rate setpoints the autopilot used (RATE) in this "
                                      "imported DataFlash log")
        if any(t.startswith("/px4/") for t in topics):
            raise VehicleLogReadError(f"{path}: no body-rate setpoints the autopilot used "
                                      "(vehicle_rates_setpoint) in this imported ULog")
        run = log.run
        if (run is None or run.side != "vehicle") and "import" not in log.metadata:
            raise VehicleLogReadError(
                f"{path}: an MCAP vehicle log must be the vehicle's own record (sim-vehicle --record) "
                "or an imported autopilot log (ucfas-mav log import); this one is the bridge's"
            )
        # the vehicle's own record sends ATTITUDE_TARGET (tx); an imported tlog receives it (rx)
        # (iter_messages on the topics, not iter_decoded: the same messages, 9 % less CPU)
        by_topic = {f"/mavlink/{d}/{k}": k for k in _MAVLINK_KINDS for d in ("tx", "rx")}
        mav: dict[str, list[tuple]] = {k: [] for k in _MAVLINK_KINDS}
        for msg in log.iter_messages([t for t in by_topic if t in topics]):
            kind = by_topic[msg.topic]
            row = _mavlink_rows(kind, msg.json())
            if row is not None:
                mav[kind].append(row)
        return _build(path, "mcap", "ATTITUDE_TARGET", _arr(mav["ATTITUDE_TARGET"], 5),
                      _arr(mav["ATTITUDE"], 4), _arr(mav["LOCAL_POSITION_NED"], 4))


#: The MAVLink messages read from an MCAP's decoded topics (``/mavlink/{rx,tx}/<NAME>``).
_MAVLINK_KINDS = ("ATTITUDE_TARGET", "ATTITUDE", "LOCAL_POSITION_NED")


def _pick(m: dict, field: str) -> float:
    name, _, index = field.partition(".")
    v = m[name]
    return v[int(index)] if index else v


def read_vehicle_log(path: str | Path) -> VehicleLog:
    """Read the autopilot's log of a flight (format by content: ULog, DataFlash, MCAP; else tlog).

    Raises:
        VehicleLogReadError: missing, unreadable, or no body-rate setpoints in it.
    """
    p = Path(path)
    if not p.is_file():
        raise VehicleLogReadError(f"{p}: no such file")
    try:
        with p.open("rb") as f:
            head = f.read(8)
    except OSError as exc:
        raise VehicleLogReadError(f"{p}: cannot read: {exc.strerror or exc}") from None
    if head.startswith(b"ULog"):
        return _read_ulog(p)
    if head.startswith(b"\x89MCAP"):
        return _read_mcap(p)
    if head.startswith(b"\xa3\x95"):
        return _read_dataflash(p)
    if p.suffix.lower() == ".tlog":
        return _read_tlog(p)
    raise VehicleLogReadError(f"{p}: not a PX4 ULog, ArduPilot DataFlash log, MCAP or .tlog")
