"""``analyze OUT.mcap`` of an imported autopilot log (``ucfas-mav log import``: PX4 ULog,
ArduPilot DataFlash, MAVLink tlog): what the autopilot logged, as a report.

Read through :func:`ucfas_mav.log.reader.open_log` (one pass over the file), the report gives
the mode and arming timeline, attitude and body-rate setpoints against the estimate, local
position and velocity (against their setpoints where logged), actuator outputs and the
rate of every topic, as PNGs, an HTML page with zoomable plots (``report.html``) and JSON
(``autopilot.json``; ``analyze --json`` prints the same object).

One time axis per log: its MCAP log time, the vehicle's time since boot for ULog and
DataFlash, the host's clock from the first message for a tlog (the clock the import wrote).

Where each quantity comes from (field names and units from the autopilots' sources):

* PX4 (``/px4/<topic>``, ``msg/*.msg``): ``vehicle_status`` ``nav_state`` and
  ``arming_state`` (2 = ARMED; ``actuator_armed.armed`` without it); ``vehicle_attitude``
  ``q`` (w, x, y, z, body FRD to NED) and ``vehicle_attitude_setpoint`` ``q_d`` (or
  ``roll_body/pitch_body/yaw_body``) [rad]; ``vehicle_angular_velocity`` ``xyz`` and
  ``vehicle_rates_setpoint`` ``roll/pitch/yaw`` [rad/s, FRD]; ``vehicle_local_position``
  and ``vehicle_local_position_setpoint`` ``x/y/z`` [m] and ``vx/vy/vz`` [m/s], NED;
  ``actuator_outputs`` ``output[:noutputs]``.
* ArduPilot (``/ardupilot/<TYPE>``, ``libraries/AP_Logger/LogStructure.h`` and the vehicles'
  ``Log.cpp``): ``MODE`` ``ModeNum``; ``ARM`` ``ArmState``, else ``EV`` ``Id`` 10 / 11
  (ARMED / DISARMED, ``AP_Logger.h`` ``LogEvent``), else ``STAT`` ``Armed``; ``ATT``
  ``Roll/Pitch/Yaw`` and ``DesRoll/DesPitch/DesYaw`` [deg], else the EKF's ``XKF1`` /
  ``NKF1`` (core 0); ``RATE`` ``R/P/Y`` and ``RDes/PDes/YDes`` [deg/s], else the rate PIDs'
  ``PIDR/PIDP/PIDY`` ``Act`` and ``Tar`` (``AC_AttitudeControl_Multi::rate_controller_run``
  feeds them rad/s); ``XKF1`` / ``NKF1`` ``PN/PE/PD`` [m] and ``VN/VE/VD`` [m/s]; ``RCOU``
  ``C1...`` [PWM us].
* tlog (``/mavlink/rx/<NAME>``, common.xml): the vehicle's HEARTBEAT (modes decoded as in
  the bridge's analysis); ATTITUDE, ATTITUDE_TARGET (``q``, ``body_*_rate``);
  LOCAL_POSITION_NED and POSITION_TARGET_LOCAL_NED, else GLOBAL_POSITION_INT (velocity
  ``vx/vy/vz`` [cm/s]; position north/east on a flat earth from the first fix, down from
  ``relative_alt``); SERVO_OUTPUT_RAW ``servo1_raw...`` [PWM us].

What an autopilot log cannot give is said, not computed: there is no reference trajectory
(no tracking error), no bridge control loop (no loop latency, no setpoint timing).
"""

from __future__ import annotations

import itertools
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ucfas_mav.log.reader import LogError, LogFile, open_log
from ucfas_mav.log.schemas import decode_float
from ucfas_mav.mavlink.modes import ARDUCOPTER_MODES

__all__ = [
    "AutopilotAnalysis",
    "ModeSpan",
    "Series",
    "TopicRate",
    "analyze_autopilot",
    "is_autopilot_import",
    "write_autopilot_report",
]

#: PX4 ``vehicle_status.nav_state`` names (``msg/VehicleStatus.msg``); numbers that were
#: renamed or freed between releases (6-9, 11, 16) are shown as numbers.
PX4_NAV_STATES: dict[int, str] = {
    0: "MANUAL",
    1: "ALTCTL",
    2: "POSCTL",
    3: "AUTO_MISSION",
    4: "AUTO_LOITER",
    5: "AUTO_RTL",
    10: "ACRO",
    12: "DESCEND",
    13: "TERMINATION",
    14: "OFFBOARD",
    15: "STAB",
    17: "AUTO_TAKEOFF",
    18: "AUTO_LAND",
    19: "AUTO_FOLLOW_TARGET",
    20: "AUTO_PRECLAND",
    21: "ORBIT",
    22: "AUTO_VTOL_TAKEOFF",
}
_PX4_ARMING_STATE_ARMED = 2
_AP_EVENT_ARMED, _AP_EVENT_DISARMED = 10, 11
_DEG = math.pi / 180.0
_EARTH_RADIUS_M = 6_378_137.0  # WGS-84 equatorial radius
_MAV_MODE_FLAG_SAFETY_ARMED = 128
_MAV_AUTOPILOT_INVALID = 8

#: The pairs compared: (estimate, setpoint, label).
PAIRS: tuple[tuple[str, str, str], ...] = (
    ("attitude", "attitude_setpoint", "attitude"),
    ("rates", "rates_setpoint", "body rates"),
    ("position", "position_setpoint", "position"),
    ("velocity", "velocity_setpoint", "velocity"),
)


@dataclass(frozen=True)
class Series:
    """One logged quantity.

    Attributes:
        source: topic and fields it was read from.
        time_s: log time [s] (see :attr:`AutopilotAnalysis.clock`), sorted.
        values: (N, k) in SI units: rad, rad/s, m, m/s; actuator outputs as logged.
        labels: the k column names.
        unit: unit of ``values`` (``"rad"``, ``"rad/s"``, ``"m"``, ``"m/s"``, ``"us"`` ...).
    """

    source: str
    time_s: np.ndarray
    values: np.ndarray
    labels: tuple[str, ...]
    unit: str

    def __len__(self) -> int:
        return int(self.time_s.size)


@dataclass(frozen=True)
class ModeSpan:
    """A time span of one flight mode (``armed`` None where the log does not say)."""

    start_s: float
    end_s: float
    mode: str
    armed: bool | None


@dataclass(frozen=True)
class TopicRate:
    """Messages of one topic: count, mean rate [Hz] over its span, longest gap [s]."""

    topic: str
    count: int
    rate_hz: float
    max_gap_s: float


@dataclass(frozen=True)
class AutopilotAnalysis:
    """An imported autopilot log, analysed.

    Attributes:
        path: the MCAP file. source: the autopilot log it was imported from.
        format: ``"ulog"``, ``"dataflash"`` or ``"tlog"``. autopilot: ``"PX4"``, ``"ArduPilot"``.
        vehicle: firmware as the log names it (``"ArduCopter V4.5.7 (2a3dc4b7)"``), or ``""``.
        clock: ``"vehicle"`` (time since boot) or ``"host"`` (seconds from the first message).
        start_s, end_s: first and last log time [s].
        modes: mode spans in time order. armed_s: (start, end) of each armed span [s].
        series: the quantities found, by name (``attitude``, ``attitude_setpoint``, ``rates``,
            ``rates_setpoint``, ``position``, ``position_setpoint``, ``velocity``,
            ``velocity_setpoint``, ``actuators``).
        topic_rates: every topic's message rate.
        not_computed: what the log cannot give, one sentence each.
    """

    path: Path
    source: str
    format: str
    autopilot: str
    vehicle: str
    clock: str
    start_s: float
    end_s: float
    modes: tuple[ModeSpan, ...]
    armed_s: tuple[tuple[float, float], ...]
    series: dict[str, Series]
    topic_rates: tuple[TopicRate, ...]
    not_computed: tuple[str, ...] = field(default_factory=tuple)

    @property
    def time_label(self) -> str:
        return (
            "vehicle time since boot [s]"
            if self.clock == "vehicle"
            else "host time from the first message [s]"
        )

    @property
    def arming_known(self) -> bool:
        """Whether the log says when the vehicle was armed."""
        return any(m.armed is not None for m in self.modes)

    def setpoint_error(self, estimate: str, setpoint: str) -> tuple[np.ndarray, np.ndarray] | None:
        """(time [s], estimate minus the setpoint in force (N, k)), angles wrapped to
        [-pi, pi); while armed (the whole log when it never shows the vehicle armed); None
        without both series."""
        e, s = self.series.get(estimate), self.series.get(setpoint)
        if e is None or s is None or not len(e) or not len(s):
            return None
        k = np.searchsorted(s.time_s, e.time_s, side="right") - 1
        ok = k >= 0
        if self.armed_s:
            armed = np.zeros(e.time_s.size, dtype=bool)
            for a, b in self.armed_s:
                armed |= (e.time_s >= a) & (e.time_s <= b)
            ok &= armed
        err = e.values[ok] - s.values[k[ok]]
        if e.unit == "rad":
            err = (err + math.pi) % (2.0 * math.pi) - math.pi
        return e.time_s[ok], err

    def to_dict(self) -> dict[str, object]:
        """Everything but the samples, JSON-ready (None where nothing can be computed)."""

        def fin(x: float) -> float | None:
            return float(x) if math.isfinite(x) else None

        tracking: dict[str, object] = {}
        for est, sp, _ in PAIRS:
            got = self.setpoint_error(est, sp)
            if got is None:
                continue
            _, err = got
            cols = self.series[est].labels
            stats = {}
            for j, name in enumerate(cols):
                v = err[:, j][np.isfinite(err[:, j])]
                stats[name] = {
                    "rms": fin(float(np.sqrt(np.mean(v * v)))) if v.size else None,
                    "max_abs": fin(float(np.max(np.abs(v)))) if v.size else None,
                    "samples": int(v.size),
                }
            tracking[est] = {"unit": self.series[est].unit, "per_axis": stats}
        return {
            "kind": "autopilot_log",
            "log": str(self.path),
            "source": self.source,
            "format": self.format,
            "autopilot": self.autopilot,
            "vehicle": self.vehicle,
            "clock": self.clock,
            "start_s": fin(self.start_s),
            "end_s": fin(self.end_s),
            "duration_s": fin(self.end_s - self.start_s),
            "armed_s": [[fin(a), fin(b)] for a, b in self.armed_s],
            "arming_known": self.arming_known,
            "armed_total_s": fin(sum(b - a for a, b in self.armed_s)) if self.arming_known else None,
            "modes": [
                {"start_s": fin(m.start_s), "end_s": fin(m.end_s), "mode": m.mode, "armed": m.armed}
                for m in self.modes
            ],
            "series": {
                name: {
                    "source": s.source,
                    "samples": len(s),
                    "unit": s.unit,
                    "labels": list(s.labels),
                    "rate_hz": fin(_rate(s.time_s)),
                }
                for name, s in self.series.items()
            },
            "estimate_minus_setpoint": tracking,
            "topics": [
                {"topic": r.topic, "count": r.count, "rate_hz": fin(r.rate_hz), "max_gap_s": fin(r.max_gap_s)}
                for r in self.topic_rates
            ],
            "not_computed": list(self.not_computed),
        }

    def describe(self) -> str:
        """A few lines for the terminal."""
        d = self.to_dict()
        armed = d["armed_total_s"]
        lines = [
            f"autopilot log {self.source} ({self.format}, {self.autopilot}"
            + (f", {self.vehicle}" if self.vehicle else "")
            + f"): {self.end_s - self.start_s:.1f} s of "
            f"{self.clock} time, {len(self.topic_rates)} topics, "
            + (f"armed {armed:.1f} s" if armed is not None else "arming not logged"),
            "  modes: "
            + (
                ", ".join(
                    f"{m.mode}{' (armed)' if m.armed else ''} {m.start_s:.1f}-{m.end_s:.1f} s"
                    for m in self.modes[:12]
                )
                or "-"
            )
            + (f" (+{len(self.modes) - 12} more)" if len(self.modes) > 12 else ""),
            "  series: " + (", ".join(f"{k} {len(s)} ({s.source})" for k, s in self.series.items()) or "-"),
        ]
        for est, info in d["estimate_minus_setpoint"].items():  # type: ignore[union-attr]
            unit = info["unit"]
            scale, shown = (180.0 / math.pi, "deg" + unit[3:]) if unit.startswith("rad") else (1.0, unit)
            parts = [
                f"{axis} {v['rms'] * scale:.3g}"
                for axis, v in info["per_axis"].items()
                if v["rms"] is not None
            ]
            lines.append(f"  {est} - setpoint RMS [{shown}]: " + (", ".join(parts) or "-"))
        lines += [f"  not computed: {text}" for text in self.not_computed]
        return "\n".join(lines)


def _rate(t: np.ndarray) -> float:
    return (t.size - 1) / float(t[-1] - t[0]) if t.size > 1 and t[-1] > t[0] else math.nan


# --- reading ---------------------------------------------------------------------------


def is_autopilot_import(path: str | Path) -> bool:
    """Whether an MCAP file is a ``log import`` of an autopilot log (False if unreadable)."""
    try:
        with open_log(path) as log:
            return "import" in log.metadata and log.run is None
    except LogError:
        return False


def _num(v: Any) -> float:
    try:
        return decode_float(v) if v is not None else math.nan
    except (TypeError, ValueError):
        return math.nan


class _Rows:
    """Decoded messages of the wanted topics, by topic: (log time [s], JSON dict)."""

    def __init__(self) -> None:
        self.by_topic: dict[str, list[tuple[float, dict[str, Any]]]] = {}

    def get(self, topic: str) -> list[tuple[float, dict[str, Any]]]:
        return self.by_topic.get(topic, [])


def _series(
    rows: list[tuple[float, dict[str, Any]]],
    fields: Sequence[str],
    labels: Sequence[str],
    unit: str,
    source: str,
    scale: float = 1.0,
    keep: Callable[[dict[str, Any]], bool] | None = None,
) -> Series | None:
    """A series of the named fields (``name`` or ``name.index``) of the rows, scaled."""
    t: list[float] = []
    vals: list[list[float]] = []
    for ts, m in rows:
        if keep is not None and not keep(m):
            continue
        row = []
        for f in fields:
            name, _, index = f.partition(".")
            v = m.get(name)
            if index and isinstance(v, list):
                v = v[int(index)] if int(index) < len(v) else None
            row.append(_num(v) * scale)
        if not any(math.isfinite(x) for x in row):
            continue
        t.append(ts)
        vals.append(row)
    if not t:
        return None
    tt = np.asarray(t, dtype=float)
    order = np.argsort(tt, kind="stable")
    return Series(source, tt[order], np.asarray(vals, dtype=float)[order], tuple(labels), unit)


def _quat_euler(q: np.ndarray) -> np.ndarray:
    """ZYX Euler angles (roll, pitch, yaw) [rad] of (N, 4) unit quaternions (w, x, y, z)."""
    w, x, y, z = q[:, 0], q[:, 1], q[:, 2], q[:, 3]
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.column_stack([roll, pitch, yaw])


def _euler_of(s: Series | None, source: str) -> Series | None:
    if s is None:
        return None
    return Series(source, s.time_s, _quat_euler(s.values), _RPY, "rad")


_RPY = ("roll", "pitch", "yaw")
_NED = ("north", "east", "down")


def _vec(rows: _Rows, topic: str, fields: str, unit: str, **kw: Any) -> Series | None:
    """Three fields (space-separated names) of a topic as roll/pitch/yaw (angles) or
    north/east/down (lengths) columns; the source names the topic's last part and the fields."""
    names = fields.split()
    labels = _RPY if unit.startswith("rad") else _NED
    source = f"{topic.rsplit('/', 1)[1] if topic.startswith('/mavlink/') else topic} {'/'.join(names)}"
    return _series(rows.get(topic), names, labels, unit, kw.pop("source", source), **kw)


def _spans(t: np.ndarray, keys: list[Any], end_s: float) -> list[tuple[float, float, Any]]:
    """Runs of equal keys: (start, end, key); a run ends where the next starts, the last at end_s."""
    out: list[tuple[float, float, Any]] = []
    for i, k in enumerate(keys):
        if out and out[-1][2] == k:
            continue
        if out:
            out[-1] = (out[-1][0], float(t[i]), out[-1][2])
        out.append((float(t[i]), end_s, k))
    return out


def _combine(
    modes: list[tuple[float, float, str]], armed: list[tuple[float, float, bool]], end_s: float
) -> tuple[tuple[ModeSpan, ...], tuple[tuple[float, float], ...]]:
    """Mode spans split where arming changes; the armed spans."""
    armed_spans = tuple((a, b) for a, b, v in armed if v)
    if not modes:
        modes = [(a, b, "unknown mode") for a, b, _ in armed]
    cuts = sorted({a for a, _, _ in modes} | {a for a, _, _ in armed} | {b for _, b, _ in modes})
    out: list[ModeSpan] = []
    for a, b in itertools.pairwise(cuts):
        mode = next((m for s, e, m in modes if s <= a < e), None)
        if mode is None:
            continue
        state = next((v for s, e, v in armed if s <= a < e), None)
        if out and out[-1].mode == mode and out[-1].armed == state and out[-1].end_s == a:
            out[-1] = ModeSpan(out[-1].start_s, b, mode, state)
        else:
            out.append(ModeSpan(a, b, mode, state))
    return tuple(out), armed_spans


def _px4(rows: _Rows, end_s: float) -> tuple[dict[str, Series | None], list, list, list[str]]:
    notes: list[str] = []
    status = rows.get("/px4/vehicle_status")
    modes: list = []
    armed: list = []
    if status:
        t = np.array([r[0] for r in status])
        nav = [
            int(_num(m.get("nav_state"))) if math.isfinite(_num(m.get("nav_state"))) else -1
            for _, m in status
        ]
        modes = [(a, b, PX4_NAV_STATES.get(k, f"NAV_STATE({k})")) for a, b, k in _spans(t, nav, end_s)]
        arm = [_num(m.get("arming_state")) == _PX4_ARMING_STATE_ARMED for _, m in status]
        armed = _spans(t, arm, end_s)
    elif rows.get("/px4/actuator_armed"):
        aa = rows.get("/px4/actuator_armed")
        armed = _spans(np.array([r[0] for r in aa]), [bool(_num(m.get("armed")) == 1) for _, m in aa], end_s)
        notes.append("flight modes: no vehicle_status in this ULog")
    sp = rows.get("/px4/vehicle_attitude_setpoint")
    att_sp = _euler_of(
        _series(sp, [f"q_d.{i}" for i in range(4)], "wxyz", "", ""), "/px4/vehicle_attitude_setpoint q_d"
    )
    if att_sp is None:
        att_sp = _vec(rows, "/px4/vehicle_attitude_setpoint", "roll_body pitch_body yaw_body", "rad")
    rates = _vec(
        rows,
        "/px4/vehicle_angular_velocity",
        "xyz.0 xyz.1 xyz.2",
        "rad/s",
        source="/px4/vehicle_angular_velocity xyz",
    )
    if rates is None:  # PX4 before vehicle_angular_velocity
        rates = _vec(rows, "/px4/vehicle_attitude", "rollspeed pitchspeed yawspeed", "rad/s")
    att = _series(rows.get("/px4/vehicle_attitude"), [f"q.{i}" for i in range(4)], "wxyz", "", "")
    lp, lps = "/px4/vehicle_local_position", "/px4/vehicle_local_position_setpoint"
    series = {
        "attitude": _euler_of(att, "/px4/vehicle_attitude q"),
        "attitude_setpoint": att_sp,
        "rates": rates,
        "rates_setpoint": _vec(rows, "/px4/vehicle_rates_setpoint", "roll pitch yaw", "rad/s"),
        "position": _vec(rows, lp, "x y z", "m"),
        "velocity": _vec(rows, lp, "vx vy vz", "m/s"),
        "position_setpoint": _vec(rows, lps, "x y z", "m"),
        "velocity_setpoint": _vec(rows, lps, "vx vy vz", "m/s"),
        "actuators": _px4_outputs(rows.get("/px4/actuator_outputs")),
    }
    return series, modes, armed, notes


def _px4_outputs(rows: list[tuple[float, dict[str, Any]]]) -> Series | None:
    n = max(
        (int(_num(m.get("noutputs"))) for _, m in rows if math.isfinite(_num(m.get("noutputs")))), default=0
    )
    n = min(n, 16)
    if n <= 0:
        return None
    return _series(
        rows,
        [f"output.{i}" for i in range(n)],
        [f"output {i + 1}" for i in range(n)],
        "as output (PWM us on PWM outputs)",
        f"/px4/actuator_outputs output[0:{n}]",
    )


def _ardupilot(
    rows: _Rows, end_s: float, vehicle: str
) -> tuple[dict[str, Series | None], list, list, list[str]]:
    notes: list[str] = []
    copter = vehicle.startswith("ArduCopter")
    mode_rows = rows.get("/ardupilot/MODE")
    modes: list = []
    if mode_rows:
        t = np.array([r[0] for r in mode_rows])
        nums = [int(_num(m.get("ModeNum", m.get("Mode")))) for _, m in mode_rows]
        names = [ARDUCOPTER_MODES.get(k, f"MODE({k})") if copter else f"MODE({k})" for k in nums]
        modes = _spans(t, names, end_s)
        if not copter:
            notes.append(
                f"mode names: the table is ArduCopter's; {vehicle or 'this vehicle'} shows mode numbers"
            )
    armed: list = []
    if rows.get("/ardupilot/ARM"):
        r = rows.get("/ardupilot/ARM")
        armed = _spans(np.array([x[0] for x in r]), [bool(_num(m.get("ArmState")) == 1) for _, m in r], end_s)
    elif any(
        _num(m.get("Id")) in (_AP_EVENT_ARMED, _AP_EVENT_DISARMED) for _, m in rows.get("/ardupilot/EV")
    ):
        ev = [
            (t, _num(m.get("Id")) == _AP_EVENT_ARMED)
            for t, m in rows.get("/ardupilot/EV")
            if _num(m.get("Id")) in (_AP_EVENT_ARMED, _AP_EVENT_DISARMED)
        ]
        first = ev[0][0]
        start = [(min(first, _first_time(rows)), first, not ev[0][1])] if first > _first_time(rows) else []
        armed = start + _spans(np.array([t for t, _ in ev]), [v for _, v in ev], end_s)
    elif rows.get("/ardupilot/STAT"):
        r = rows.get("/ardupilot/STAT")
        armed = _spans(np.array([x[0] for x in r]), [bool(_num(m.get("Armed")) == 1) for _, m in r], end_s)
    if not armed:
        notes.append("arming: no ARM, EV arming event or STAT in this DataFlash log")
    ekf_topic = "/ardupilot/XKF1" if rows.get("/ardupilot/XKF1") else "/ardupilot/NKF1"
    core0 = (lambda m: _num(m.get("C", 0)) == 0) if ekf_topic.endswith("XKF1") else None
    att = _vec(rows, "/ardupilot/ATT", "Roll Pitch Yaw", "rad", scale=_DEG)
    if att is None:
        att = _vec(rows, ekf_topic, "Roll Pitch Yaw", "rad", scale=_DEG, keep=core0)
    att_sp = _vec(rows, "/ardupilot/ATT", "DesRoll DesPitch DesYaw", "rad", scale=_DEG)
    if att_sp is None:
        notes.append("attitude setpoint: no ATT in this DataFlash log (LOG_BITMASK)")
    rates = _vec(rows, "/ardupilot/RATE", "R P Y", "rad/s", scale=_DEG)
    rates_sp = _vec(rows, "/ardupilot/RATE", "RDes PDes YDes", "rad/s", scale=_DEG)
    if rates is None and copter:
        rates, rates_sp = _pid_rates(rows, "Act"), _pid_rates(rows, "Tar")
    if rates_sp is None:
        notes.append(
            "body-rate setpoint: no RATE"
            + (" or rate PIDs (PIDR/PIDP/PIDY)" if copter else "")
            + " in this DataFlash log (LOG_BITMASK)"
        )
    series = {
        "attitude": att,
        "attitude_setpoint": att_sp,
        "rates": rates,
        "rates_setpoint": rates_sp,
        "position": _vec(rows, ekf_topic, "PN PE PD", "m", keep=core0),
        "velocity": _vec(rows, ekf_topic, "VN VE VD", "m/s", keep=core0),
        "actuators": _rcou(rows.get("/ardupilot/RCOU")),
    }
    notes.append("position and velocity setpoints: not read from DataFlash logs")
    return series, modes, armed, notes


def _first_time(rows: _Rows) -> float:
    return min((r[0][0] for r in rows.by_topic.values() if r), default=0.0)


def _pid_rates(rows: _Rows, field_name: str) -> Series | None:
    """Roll, pitch, yaw of the rate PIDs' target or actual value [rad/s], on PIDR's times."""
    parts = [
        _series(rows.get(f"/ardupilot/{t}"), [field_name], [axis], "rad/s", "")
        for t, axis in (("PIDR", "roll"), ("PIDP", "pitch"), ("PIDY", "yaw"))
    ]
    if any(p is None for p in parts):
        return None
    base = parts[0]
    cols = [base.values[:, 0]]
    for p in parts[1:]:
        k = np.clip(np.searchsorted(p.time_s, base.time_s), 0, len(p) - 1)
        near = np.abs(p.time_s[k] - base.time_s) <= 0.01  # the three are logged together
        cols.append(np.where(near, p.values[k, 0], np.nan))
    return Series(
        f"/ardupilot/PIDR|PIDP|PIDY {field_name}", base.time_s, np.column_stack(cols), _RPY, "rad/s"
    )


def _rcou(rows: list[tuple[float, dict[str, Any]]]) -> Series | None:
    if not rows:
        return None
    channels = [k for k in rows[0][1] if k.startswith("C") and k[1:].isdigit()]
    s = _series(rows, channels, [f"servo {k[1:]}" for k in channels], "us", "/ardupilot/RCOU C1...")
    if s is None:
        return None
    used = [j for j in range(s.values.shape[1]) if np.nanmax(np.abs(s.values[:, j])) > 0]
    if not used:
        return None
    return Series(s.source, s.time_s, s.values[:, used], tuple(s.labels[j] for j in used), "us")


def _tlog(rows: _Rows, end_s: float) -> tuple[dict[str, Series | None], list, list, list[str]]:
    from ucfas_mav.analysis.run import decode_mode

    notes: list[str] = []
    hb = [
        (t, m)
        for t, m in rows.get("/mavlink/rx/HEARTBEAT")
        if _num(m.get("autopilot")) != _MAV_AUTOPILOT_INVALID
    ]
    modes: list = []
    armed: list = []
    if hb:
        t = np.array([x[0] for x in hb])
        names = [
            decode_mode(int(_num(m["autopilot"])), int(_num(m["base_mode"])), int(_num(m["custom_mode"])))
            for _, m in hb
        ]
        modes = _spans(t, names, end_s)
        armed = _spans(
            t, [bool(int(_num(m["base_mode"])) & _MAV_MODE_FLAG_SAFETY_ARMED) for _, m in hb], end_s
        )
    att_t = rows.get("/mavlink/rx/ATTITUDE_TARGET")
    target = _series(att_t, [f"q.{i}" for i in range(4)], "wxyz", "", "")
    lp, pt = "/mavlink/rx/LOCAL_POSITION_NED", "/mavlink/rx/POSITION_TARGET_LOCAL_NED"
    series: dict[str, Series | None] = {
        "attitude": _vec(rows, "/mavlink/rx/ATTITUDE", "roll pitch yaw", "rad"),
        "attitude_setpoint": _euler_of(target, "ATTITUDE_TARGET q"),
        "rates": _vec(rows, "/mavlink/rx/ATTITUDE", "rollspeed pitchspeed yawspeed", "rad/s"),
        "rates_setpoint": _vec(
            rows,
            "/mavlink/rx/ATTITUDE_TARGET",
            "body_roll_rate body_pitch_rate body_yaw_rate",
            "rad/s",
            source="ATTITUDE_TARGET body_*_rate",
        ),
        "position": _vec(rows, lp, "x y z", "m"),
        "velocity": _vec(rows, lp, "vx vy vz", "m/s"),
        "position_setpoint": _vec(rows, pt, "x y z", "m"),
        "velocity_setpoint": _vec(rows, pt, "vx vy vz", "m/s"),
        "actuators": _servo_raw(rows.get("/mavlink/rx/SERVO_OUTPUT_RAW")),
    }
    if series["position"] is None and rows.get("/mavlink/rx/GLOBAL_POSITION_INT"):
        series["position"], series["velocity"] = _global_ned(rows.get("/mavlink/rx/GLOBAL_POSITION_INT"))
        notes.append(
            "local position: no LOCAL_POSITION_NED in this tlog; north/east from GLOBAL_POSITION_INT "
            "lat/lon on a flat earth around the first fix, down = -relative_alt"
        )
    if series["attitude_setpoint"] is None:
        notes.append("attitude and body-rate setpoints: no ATTITUDE_TARGET in this tlog")
    return series, modes, armed, notes


def _servo_raw(rows: list[tuple[float, dict[str, Any]]]) -> Series | None:
    if not rows:
        return None
    names = [f"servo{i}_raw" for i in range(1, 17) if f"servo{i}_raw" in rows[0][1]]
    s = _series(rows, names, [f"servo {n[5:-4]}" for n in names], "us", "SERVO_OUTPUT_RAW servo*_raw")
    if s is None:
        return None
    used = [j for j in range(s.values.shape[1]) if np.nanmax(np.abs(s.values[:, j])) > 0]
    return (
        Series(s.source, s.time_s, s.values[:, used], tuple(s.labels[j] for j in used), "us")
        if used
        else None
    )


def _global_ned(rows: list[tuple[float, dict[str, Any]]]) -> tuple[Series | None, Series | None]:
    g = _series(rows, ["lat", "lon", "relative_alt"], ("lat", "lon", "relative_alt"), "", "")
    vel = _series(rows, ["vx", "vy", "vz"], _NED, "m/s", "GLOBAL_POSITION_INT vx/vy/vz", scale=0.01)
    if g is None:
        return None, vel
    fix = np.flatnonzero((g.values[:, 0] != 0) | (g.values[:, 1] != 0))
    if not fix.size:
        return None, vel
    lat0, lon0 = g.values[fix[0], 0] * 1e-7 * _DEG, g.values[fix[0], 1] * 1e-7 * _DEG
    lat, lon = g.values[fix, 0] * 1e-7 * _DEG, g.values[fix, 1] * 1e-7 * _DEG
    ned = np.column_stack(
        [
            (lat - lat0) * _EARTH_RADIUS_M,
            (lon - lon0) * _EARTH_RADIUS_M * math.cos(lat0),
            -g.values[fix, 2] * 1e-3,
        ]
    )
    pos = Series("GLOBAL_POSITION_INT lat/lon/relative_alt (flat earth)", g.time_s[fix], ned, _NED, "m")
    return pos, vel


#: Topics whose messages are decoded (the others are only counted), per format prefix.
_WANTED = {
    "/px4/": (
        "vehicle_status",
        "actuator_armed",
        "vehicle_attitude",
        "vehicle_attitude_setpoint",
        "vehicle_angular_velocity",
        "vehicle_rates_setpoint",
        "vehicle_local_position",
        "vehicle_local_position_setpoint",
        "actuator_outputs",
    ),
    "/ardupilot/": (
        "MODE",
        "ARM",
        "EV",
        "STAT",
        "ATT",
        "RATE",
        "PIDR",
        "PIDP",
        "PIDY",
        "XKF1",
        "NKF1",
        "RCOU",
        "VER",
        "MSG",
    ),
    "/mavlink/rx/": (
        "HEARTBEAT",
        "ATTITUDE",
        "ATTITUDE_TARGET",
        "LOCAL_POSITION_NED",
        "POSITION_TARGET_LOCAL_NED",
        "GLOBAL_POSITION_INT",
        "SERVO_OUTPUT_RAW",
    ),
}


def analyze_autopilot(path: str | Path) -> AutopilotAnalysis:
    """Analyse an imported autopilot log (see the module).

    Raises:
        LogError: unreadable, or not a ``log import`` of an autopilot log.
    """
    p = Path(path)
    with open_log(p) as log:
        record = log.metadata.get("import")
        if record is None or log.run is not None:
            raise LogError(f"{p}: not an imported autopilot log (ucfas-mav log import)")
        fmt = record.get("format", "")
        prefix = {"ulog": "/px4/", "dataflash": "/ardupilot/", "tlog": "/mavlink/rx/"}.get(fmt)
        if prefix is None:
            raise LogError(f"{p}: imported from an unknown format {fmt!r}")
        rows, rates, t0_ns, t1_ns = _read(log, {prefix + name for name in _WANTED[prefix]})
    host = fmt == "tlog"
    origin_ns = t0_ns if host else 0
    for lst in rows.by_topic.values():  # log time [ns] -> seconds on the report's axis
        for i, (t, m) in enumerate(lst):
            lst[i] = ((t - origin_ns) * 1e-9, m)
    start_s, end_s = (t0_ns - origin_ns) * 1e-9, (t1_ns - origin_ns) * 1e-9
    vehicle = _vehicle_name(rows, fmt)
    if fmt == "ulog":
        found, modes, armed, notes = _px4(rows, end_s)
        autopilot = "PX4"
    elif fmt == "dataflash":
        found, modes, armed, notes = _ardupilot(rows, end_s, vehicle)
        autopilot = "ArduPilot"
    else:
        found, modes, armed, notes = _tlog(rows, end_s)
        autopilot = _tlog_autopilot(rows)
    series = {k: v for k, v in found.items() if v is not None}
    for key in ("attitude", "rates", "position", "velocity", "actuators"):
        if key not in series:
            notes.append(f"{key.replace('_', ' ')}: not in this log")
    notes += [
        "tracking error: an autopilot log holds no reference trajectory (analyze the bridge's log of the "
        "flight, with --vehicle-log FILE for the join)",
        "loop latency and setpoint timing: no bridge control steps in an autopilot log",
    ]
    span_modes, armed_s = _combine(modes, armed, end_s)
    return AutopilotAnalysis(
        path=p,
        source=record.get("source", p.name),
        format=fmt,
        autopilot=autopilot,
        vehicle=vehicle,
        clock="host" if host else "vehicle",
        start_s=start_s,
        end_s=end_s,
        modes=span_modes,
        armed_s=armed_s,
        series=series,
        topic_rates=rates,
        not_computed=tuple(dict.fromkeys(notes)),
    )


def _read(log: LogFile, wanted: set[str]) -> tuple[_Rows, tuple[TopicRate, ...], int, int]:
    """One pass: the wanted topics decoded, every topic's message times counted."""
    rows = _Rows()
    times: dict[str, list[int]] = {}
    for msg in log.iter_messages():
        times.setdefault(msg.topic, []).append(msg.log_time_ns)
        if msg.topic in wanted:
            try:
                data = msg.json()
            except ValueError:
                continue  # one bad message is skipped
            if isinstance(data, dict):
                rows.by_topic.setdefault(msg.topic, []).append((msg.log_time_ns, data))
    rates = []
    first, last = None, None
    for topic, ts in times.items():
        t = np.sort(np.asarray(ts, dtype=np.int64))
        first = t[0] if first is None else min(first, t[0])
        last = t[-1] if last is None else max(last, t[-1])
        gaps = np.diff(t) * 1e-9
        rates.append(
            TopicRate(topic, int(t.size), _rate(t * 1e-9), float(gaps.max()) if gaps.size else math.nan)
        )
    rates.sort(key=lambda r: (-r.count, r.topic))
    return rows, tuple(rates), int(first or 0), int(last or 0)


def _vehicle_name(rows: _Rows, fmt: str) -> str:
    if fmt == "dataflash":
        for _, m in rows.get("/ardupilot/VER"):
            if isinstance(m.get("FWS"), str) and m["FWS"]:
                return m["FWS"]
        for _, m in rows.get("/ardupilot/MSG"):
            text = m.get("Message")
            if isinstance(text, str) and text.startswith("Ardu"):
                return text
    return ""


def _tlog_autopilot(rows: _Rows) -> str:
    for _, m in rows.get("/mavlink/rx/HEARTBEAT"):
        ap = _num(m.get("autopilot"))
        if ap == 12:
            return "PX4"
        if ap == 3:
            return "ArduPilot"
    return "MAVLink"


# --- the report --------------------------------------------------------------------------


def _shade_armed(ax, a: AutopilotAnalysis) -> None:
    for lo, hi in a.armed_s:
        ax.axvspan(lo, hi, color="tab:red", alpha=0.06, lw=0)


def _plot_pairs(a: AutopilotAnalysis, est: str, sp: str, title: str):
    from ucfas_mav.analysis.report import _figure, _legend_outside, envelope

    e, s = a.series.get(est), a.series.get(sp)
    base = e if e is not None else s
    if base is None:
        return None
    angle = base.unit.startswith("rad")
    scale = 180.0 / math.pi if angle else 1.0
    unit = ("deg" + base.unit[3:]) if angle else base.unit
    n = len(base.labels)
    fig = _figure(11, 2.2 * n + 1.0)
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    for j, ax in enumerate(axes):
        for series, label, style in (
            (e, "estimate", {"lw": 0.9, "color": "tab:blue"}),
            (s, "setpoint", {"lw": 0.9, "color": "tab:orange", "ls": "--"}),
        ):
            if series is None:
                continue
            k = envelope(series.values[:, j])
            ax.plot(
                series.time_s[k], series.values[k, j] * scale, label=f"{label} ({series.source})", **style
            )
        _shade_armed(ax, a)
        ax.set_ylabel(f"{base.labels[j]} [{unit}]")
        ax.grid(alpha=0.3)
    _legend_outside(axes[0], ncol=2)
    axes[-1].set_xlabel(a.time_label + ("; armed shaded" if a.armed_s else ""))
    fig.suptitle(f"{title}: {a.source}")
    return fig


def _plot_timeline(a: AutopilotAnalysis):
    from ucfas_mav.analysis.report import _figure

    fig = _figure(11, 2.6)
    ax = fig.subplots()
    names = list(dict.fromkeys(m.mode for m in a.modes))
    cmap = _colors(len(names))
    for m in a.modes:
        c = cmap[names.index(m.mode)]
        ax.barh(1, m.end_s - m.start_s, left=m.start_s, height=0.6, color=c, edgecolor="black", lw=0.4)
        if m.end_s - m.start_s > 0.06 * max(a.end_s - a.start_s, 1e-9):
            ax.text((m.start_s + m.end_s) / 2, 1, m.mode, ha="center", va="center", fontsize=7)
    for lo, hi in a.armed_s:
        ax.barh(0, max(hi - lo, 1e-3 * (a.end_s - a.start_s)), left=lo, height=0.6, color="tab:red")
    handles = [_patch(cmap[i], n) for i, n in enumerate(names)] + [_patch("tab:red", "armed")]
    ax.legend(
        handles=handles, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=6, fontsize="small", frameon=False
    )
    ax.set_yticks([0, 1], ["armed", "mode"])
    ax.set_xlim(a.start_s, a.end_s if a.end_s > a.start_s else a.start_s + 1.0)
    ax.set_xlabel(a.time_label)
    ax.grid(axis="x", alpha=0.3)
    return fig


def _patch(color: Any, label: str):
    from matplotlib.patches import Patch

    return Patch(color=color, label=label)


def _colors(n: int) -> list[Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab20"]
    return [cmap(i % 20) for i in range(max(n, 1))]


def _plot_actuators(a: AutopilotAnalysis):
    from ucfas_mav.analysis.report import _figure, _legend_outside, envelope

    s = a.series.get("actuators")
    if s is None:
        return None
    fig = _figure(11, 4.0)
    ax = fig.subplots()
    for j, label in enumerate(s.labels):
        k = envelope(s.values[:, j])
        ax.plot(s.time_s[k], s.values[k, j], lw=0.8, label=label, color=_colors(len(s.labels))[j])
    _shade_armed(ax, a)
    _legend_outside(ax, ncol=8)
    ax.set_ylabel(f"output [{s.unit}]")
    ax.set_xlabel(a.time_label)
    ax.grid(alpha=0.3)
    fig.suptitle(f"actuator outputs ({s.source}): {a.source}")
    return fig


#: The report's PNGs: name -> plot.
PLOTS: dict[str, Callable[[AutopilotAnalysis], Any]] = {
    "timeline": _plot_timeline,
    "attitude": lambda a: _plot_pairs(a, "attitude", "attitude_setpoint", "attitude"),
    "rates": lambda a: _plot_pairs(a, "rates", "rates_setpoint", "body rates"),
    "position": lambda a: _plot_pairs(a, "position", "position_setpoint", "local position (NED)"),
    "velocity": lambda a: _plot_pairs(a, "velocity", "velocity_setpoint", "velocity (NED)"),
    "actuators": _plot_actuators,
}


def _interactive(a: AutopilotAnalysis) -> list[dict[str, object]]:
    from ucfas_mav.analysis.interactive import _k, _line, _stacked

    figs = []
    shapes = [
        {
            "type": "rect",
            "xref": "x",
            "yref": "paper",
            "x0": lo,
            "x1": hi,
            "y0": 0,
            "y1": 1,
            "fillcolor": "rgba(214,39,40,0.07)",
            "line": {"width": 0},
        }
        for lo, hi in a.armed_s
    ]
    for name, (est, sp) in {
        "attitude": ("attitude", "attitude_setpoint"),
        "body rates": ("rates", "rates_setpoint"),
        "position (NED)": ("position", "position_setpoint"),
        "velocity (NED)": ("velocity", "velocity_setpoint"),
    }.items():
        e, s = a.series.get(est), a.series.get(sp)
        base = e if e is not None else s
        if base is None:
            continue
        angle = base.unit.startswith("rad")
        scale = 180.0 / math.pi if angle else 1.0
        unit = ("deg" + base.unit[3:]) if angle else base.unit
        traces = []
        for j in range(len(base.labels)):
            for series, label, color, dash in (
                (e, "estimate", "#1f77b4", None),
                (s, "setpoint", "#ff7f0e", "dash"),
            ):
                if series is not None:
                    k = _k(len(series))
                    traces.append(
                        _line(
                            series.time_s[k],
                            series.values[k, j] * scale,
                            label,
                            j + 1,
                            color=color,
                            dash=dash,
                            group=label,
                            show=j == 0,
                        )
                    )
        figs.append(
            _stacked(
                f"{name}: estimate and setpoint",
                [f"{x} [{unit}]" for x in base.labels],
                traces,
                shapes=shapes,
                xlabel=a.time_label,
            )
        )
    s = a.series.get("actuators")
    if s is not None:
        k = _k(len(s))
        traces = [_line(s.time_s[k], s.values[k, j], label, 1) for j, label in enumerate(s.labels)]
        figs.append(
            _stacked(
                "actuator outputs",
                [f"output [{s.unit}]"],
                traces,
                shapes=shapes,
                xlabel=a.time_label,
                height_px=480,
            )
        )
    return figs


def write_autopilot_report(a: AutopilotAnalysis, out_dir: Path, *, plots: bool = True) -> Path:
    """Write ``report.html``, ``autopilot.json`` and (``plots``) the PNGs into ``out_dir``;
    returns the HTML file."""
    import html

    from ucfas_mav.analysis.interactive import html_figures
    from ucfas_mav.analysis.report import DPI, _html_page, _table

    out_dir.mkdir(parents=True, exist_ok=True)
    d = a.to_dict()
    (out_dir / "autopilot.json").write_text(json.dumps(d, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    images: list[str] = []
    if plots:
        for name, plot in PLOTS.items():
            fig = plot(a)
            if fig is None:
                continue
            path = out_dir / f"autopilot_{name}.png"
            fig.savefig(path, dpi=DPI)
            images.append(path.name)
    body = [
        f'<p class="note">{html.escape(a.source)}: {html.escape(a.format)} log of {html.escape(a.autopilot)}'
        + (f" ({html.escape(a.vehicle)})" if a.vehicle else "")
        + f", imported as {html.escape(a.path.name)}. "
        f"Time axis: {html.escape(a.time_label)}.</p>",
        "<h2>Modes and arming</h2>",
        _table(
            [
                (
                    f"{m.start_s:.3f}",
                    f"{m.end_s:.3f}",
                    f"{m.end_s - m.start_s:.3f}",
                    m.mode,
                    {True: "armed", False: "disarmed", None: "-"}[m.armed],
                )
                for m in a.modes
            ],
            ["start [s]", "end [s]", "duration [s]", "mode", "arming"],
        ),
        "<h2>Estimate minus setpoint" + (" (while armed)" if a.armed_s else "") + "</h2>",
    ]
    rows = []
    for est, info in d["estimate_minus_setpoint"].items():  # type: ignore[union-attr]
        for axis, v in info["per_axis"].items():
            rows.append(
                (
                    est,
                    axis,
                    info["unit"],
                    "-" if v["rms"] is None else f"{v['rms']:.4g}",
                    "-" if v["max_abs"] is None else f"{v['max_abs']:.4g}",
                    v["samples"],
                )
            )
    body.append(
        _table(rows, ["quantity", "axis", "unit", "RMS", "max |.|", "samples"])
        if rows
        else "<p>No quantity with both an estimate and a setpoint in this log.</p>"
    )
    body += [
        "<h2>Not computed</h2>",
        "<ul>" + "".join(f"<li>{html.escape(t)}</li>" for t in a.not_computed) + "</ul>",
        "<h2>Series</h2>",
        _table(
            [
                (
                    k,
                    v["source"],
                    v["samples"],
                    v["unit"],
                    "-" if v["rate_hz"] is None else f"{v['rate_hz']:.3g}",
                )
                for k, v in d["series"].items()
            ],
            ["series", "source", "samples", "unit", "rate [Hz]"],
        ),
    ]  # type: ignore[union-attr]
    figs = _interactive(a)
    if figs:
        body += [
            "<h2>Interactive plots</h2>",
            '<p class="note">Drag to zoom, double-click to reset.</p>',
            html_figures(figs),
        ]
    if images:
        body += ["<h2>Figures</h2>"] + [f'<p><a href="{n}"><img src="{n}" alt="{n}"></a></p>' for n in images]
    body += [
        "<h2>Message rates</h2>",
        _table(
            [
                (
                    r.topic,
                    r.count,
                    "-" if not math.isfinite(r.rate_hz) else f"{r.rate_hz:.3g}",
                    "-" if not math.isfinite(r.max_gap_s) else f"{r.max_gap_s:.3g}",
                )
                for r in a.topic_rates
            ],
            ["topic", "messages", "rate [Hz]", "longest gap [s]"],
        ),
    ]
    page = out_dir / "report.html"
    page.write_text(_html_page(f"autopilot log {a.source}", body, plotly=bool(figs)), encoding="utf-8")
    return page
