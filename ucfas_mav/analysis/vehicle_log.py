"""The autopilot's own log of a flight, as the series :mod:`ucfas_mav.analysis.vehicle_join`
joins with the bridge's record: the body-rate setpoint the autopilot used, its measured body
rates, its local position, all on the vehicle's clock (time since boot).

Formats and what is read (field names from the autopilots' sources):

* PX4 ULog (pyulog): ``vehicle_rates_setpoint`` ``roll/pitch/yaw`` [rad/s] and
  ``thrust_body[2]`` (the negative normalised collective thrust on a multicopter,
  ``msg/VehicleRatesSetpoint.msg``); ``vehicle_angular_velocity`` ``xyz`` [rad/s, FRD]
  (``msg/VehicleAngularVelocity.msg``); ``vehicle_local_position`` ``x/y/z`` [m, NED]
  (``msg/VehicleLocalPosition.msg``); ``timestamp`` [us since boot].
* ArduPilot DataFlash (pymavlink ``DFReader``): ``RATE`` ``RDes/PDes/YDes``, the body-rate
  target the rate PIDs are given after ArduCopter's input shaping and attitude-error
  correction (``rate_bf_targets()``), and ``R/P/Y``, the gyro rates, [deg/s: FMTU unit ``k``;
  ``rad/s`` if a log says ``E``], ``TimeUS`` the time of that gyro sample [us since boot]
  (``libraries/AC_AttitudeControl/LogStructure.h``, ``AC_AttitudeControl_Logging.cpp``
  ``Write_Rate``); ``CTUN`` ``ThI`` (the throttle the attitude controller is given: in Guided
  with a thrust setpoint, that thrust) and ``ThO`` (the motors' throttle after filtering and
  angle boost) [0..1], ``TimeUS`` (``ArduCopter/Log.cpp``). The RATE series carries no thrust
  (NaN: CTUN is logged at another rate); no local position read.
* MAVLink tlog (pymavlink) and MCAP (the bundled vehicle's ``sim-vehicle --record``, or a
  ``log import`` of any of the above): the autopilot's ATTITUDE_TARGET (``body_*_rate``
  [rad/s], ``thrust`` [0..1], ``time_boot_ms``), ATTITUDE (``roll/pitch/yawspeed``) and
  LOCAL_POSITION_NED; an imported ULog or DataFlash log is read from its ``/px4/...`` or
  ``/ardupilot/...`` topics as above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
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
        throttle_time_s: vehicle time of the throttle samples (T,) [s] (DataFlash ``CTUN``;
            empty for the other formats, whose used setpoints carry the thrust).
        throttle_in: the throttle the attitude controller was given (T,) [0..1] (``CTUN.ThI``).
        throttle_out: the motors' throttle (T,) [0..1] (``CTUN.ThO``).
    """

    path: Path
    format: str
    used_source: str
    used: SetpointSeries
    rate_time_s: np.ndarray
    rates_frd_radps: np.ndarray
    position_time_s: np.ndarray
    position_ned_m: np.ndarray
    throttle_time_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    throttle_in: np.ndarray = field(default_factory=lambda: np.zeros(0))
    throttle_out: np.ndarray = field(default_factory=lambda: np.zeros(0))


def _arr(rows: list[tuple], width: int) -> np.ndarray:
    return np.array(rows, dtype=float).reshape(-1, width)


def _sorted(t: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    order = np.argsort(t, kind="stable")
    return t[order], v[order]


def _build(
    path: Path, fmt: str, source: str, used: np.ndarray, rates: np.ndarray, pos: np.ndarray,
    throttle: np.ndarray | None = None,
) -> VehicleLog:
    if used.shape[0] == 0:
        raise VehicleLogReadError(
            f"{path}: no body-rate setpoints the autopilot used ({source}) in this {fmt} log"
        )
    rt, rv = _sorted(rates[:, 0], rates[:, 1:4])
    pt, pv = _sorted(pos[:, 0], pos[:, 1:4])
    if throttle is None:
        throttle = np.zeros((0, 3))
    tt, tv = _sorted(throttle[:, 0], throttle[:, 1:3])
    return VehicleLog(
        path=path, format=fmt, used_source=source,
        used=SetpointSeries.of(used[:, 0], used[:, 1:4], used[:, 4]),
        rate_time_s=rt, rates_frd_radps=rv, position_time_s=pt, position_ned_m=pv,
        throttle_time_s=tt, throttle_in=tv[:, 0], throttle_out=tv[:, 1],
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


#: DataFlash RATE fields: desired and measured body rates, roll/pitch/yaw.
_RATE_DESIRED = ("RDes", "PDes", "YDes")
_RATE_MEASURED = ("R", "P", "Y")


def _rate_scale(units: list[str] | None, columns: list[str]) -> float:
    """RATE's body rates to rad/s from the log's FMTU unit of ``RDes`` (deg/s unless ``rad/s``)."""
    if units and "RDes" in columns and units[columns.index("RDes")] == "rad/s":
        return 1.0
    return _DEG


def _dataflash_rows(get, scale: float) -> tuple[tuple, tuple]:
    """One RATE message's used-setpoint row and measured-rate row (``get(field)``)."""
    t = get("TimeUS") * 1e-6
    used = (t, *(float(get(f)) * scale for f in _RATE_DESIRED), math.nan)
    return used, (t, *(float(get(f)) * scale for f in _RATE_MEASURED))


def _read_dataflash(path: Path) -> VehicleLog:
    from pymavlink import DFReader

    try:
        reader = DFReader.DFReader_binary(str(path), zero_time_base=False)
    except (OSError, ValueError, IndexError, KeyError) as exc:
        raise VehicleLogReadError(f"{path}: not a readable DataFlash log ({exc})") from None
    used: list[tuple] = []
    rates: list[tuple] = []
    throttle: list[tuple] = []
    scale: float | None = None
    while True:
        try:
            m = reader.recv_match(type=["RATE", "CTUN"])
        except (ValueError, IndexError, KeyError):
            break  # a cut tail: what came before is kept
        if m is None:
            break
        try:
            if m.get_type() == "CTUN":
                throttle.append((m.TimeUS * 1e-6, float(m.ThI), float(m.ThO)))
                continue
            if scale is None:
                scale = _rate_scale(m.fmt.units, m.fmt.columns)
            u, r = _dataflash_rows(lambda f, m=m: getattr(m, f), scale)
        except (AttributeError, TypeError, ValueError):
            continue  # a message without the fields of the ArduCopter it is read as
        used.append(u)
        rates.append(r)
    return _build(path, "dataflash", "RATE", _arr(used, 5), _arr(rates, 4), np.zeros((0, 4)),
                  _arr(throttle, 3))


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
        if "/ardupilot/RATE" in topics:  # an imported DataFlash log (RATE in deg/s, as ArduCopter logs it)
            used, rates, throttle = [], [], []
            for msg in log.iter_messages([t for t in ("/ardupilot/RATE", "/ardupilot/CTUN") if t in topics]):
                m = msg.json()
                try:
                    if msg.topic == "/ardupilot/CTUN":
                        throttle.append((m["TimeUS"] * 1e-6, float(m["ThI"]), float(m["ThO"])))
                        continue
                    u, r = _dataflash_rows(m.__getitem__, _DEG)
                except (KeyError, TypeError, ValueError):
                    continue
                used.append(u)
                rates.append(r)
            return _build(path, "mcap", "RATE", _arr(used, 5), _arr(rates, 4), np.zeros((0, 4)),
                          _arr(throttle, 3))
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
