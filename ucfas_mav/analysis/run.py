"""Analysis of a recorded run (an MCAP log written by :mod:`ucfas_mav.log.recorder`).

``analyze(path)`` reads only the topics it needs and returns a :class:`RunAnalysis`:

* tracking error per NED axis and in 3-D, yaw error, saturation time and control
  effort, from ``/ucfas/step`` records of the **tracking phase only** (``phase ==
  "track"``; takeoff, hold and landing are excluded), after ``settle_s`` seconds of
  vehicle time from the first tracking step, computed by
  :func:`ucfas_mav.core.metrics.tracking_metrics` so the keys and numbers match
  ``ucfas-mav fly --json``;
* loop timing over all steps: state-received-to-setpoint-sent latency percentiles,
  setpoint period and its jitter, setpoint gaps (control periods without a setpoint,
  :func:`ucfas_mav.core.metrics.setpoint_gaps`, the number ``ucfas-mav fly --json`` prints
  under the same name; the nominal period comes from the run metadata);
* message loss from MAVLink sequence numbers of received frames (``/mavlink/raw``,
  ``dir == "rx"``), per (sysid, compid), gaps counted modulo 256 as pymavlink does;
* the vehicle's mode and arming timeline from its HEARTBEATs (PX4 custom_mode
  main/sub decoding, ArduCopter mode numbers, the SAFETY_ARMED bit of base_mode);
* the flight-plan phases of ``/ucfas/step``, step count, duration, message counts;
* what the vehicle reported doing with the setpoints: ATTITUDE_TARGET (the rate and
  thrust setpoint its controller used), ACTUATOR_OUTPUT_STATUS (motor outputs), and the
  SET_ATTITUDE_TARGET the bridge sent.

Two clocks. ``time_s`` (``*_time_s``) is **vehicle time** (time since the vehicle's boot,
from ``time_boot_ms`` / ``time_usec``), the one time axis of every figure. ``*_host_s`` is
host time from the first message of the log (MCAP publish time: the host's send/receive
time; lockstep logs put their log times on the vehicle's clock, see
:data:`ucfas_mav.log.format.CLOCK_METADATA`). Host
events without a vehicle timestamp (heartbeats) are put on vehicle time through the steps'
(state received on the host, state's vehicle time) pairs (:meth:`RunSeries.vehicle_time_of`).

Speed: the file is scanned once by :func:`ucfas_mav.log.reader.scan_topics` (the one MCAP
scanner, its columnar path); only messages of the wanted topics are kept, their JSON is
read by anchored regular expressions over each chunk's batch in the recorder's own layout
(one ``json.loads`` per batch otherwise); the statistics are numpy vector operations.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import re
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import orjson

from ucfas_mav.core.jsonsafe import strict_json
from ucfas_mav.core.metrics import (
    DEFAULT_SETTLE_S,
    TrackingMetrics,
    longest_setpoint_gap,
    setpoint_gaps,
    tracking_metrics,
    truth_at,
)
from ucfas_mav.core.types import SATURATION_MASK, Direction, FlightPhase
from ucfas_mav.log.format import (
    TOPIC_HEARTBEAT_BELIEVED,
    TOPIC_RAW,
    TOPIC_REJECTED,
    TOPIC_STEP,
    decoded_topic,
    log_time_clock,
)
from ucfas_mav.log.reader import LogError, scan_topics
from ucfas_mav.log.schemas import decode_float
from ucfas_mav.mavlink.modes import ARDUCOPTER_MODES, PX4_AUTO_SUB_MODES, PX4_MAIN_MODES, PX4_POSCTL_SUB_MODES

__all__ = [
    "ARDUCOPTER_MODES",
    "PX4_MAIN_MODES",
    "LinkLoss",
    "LogError",
    "LoopTiming",
    "ModeSegment",
    "PhaseSegment",
    "RunAnalysis",
    "RunSeries",
    "VehicleReports",
    "analyze",
    "decode_mode",
    "loop_timing",
    "message_loss",
    "mode_timeline",
    "phase_segments",
]

TRACK_PHASE = FlightPhase.TRACK.value
#: A setpoint interval from this many nominal control periods on holds a setpoint gap
#: (:func:`ucfas_mav.core.metrics.setpoint_gap_periods`).
GAP_PERIOD_FACTOR = 1.5

STEP_TOPIC = TOPIC_STEP
RAW_TOPIC = TOPIC_RAW
REJECTED_TOPIC = TOPIC_REJECTED
HEARTBEAT_TOPICS = tuple(decoded_topic(d, "HEARTBEAT") for d in Direction)
ATTITUDE_TARGET_TOPIC = decoded_topic(Direction.RX, "ATTITUDE_TARGET")
ACTUATOR_OUTPUT_TOPIC = decoded_topic(Direction.RX, "ACTUATOR_OUTPUT_STATUS")
RATE_SETPOINT_TOPIC = decoded_topic(Direction.TX, "SET_ATTITUDE_TARGET")
#: Topics kept as decoded messages with their log times.
MESSAGE_TOPICS = (ATTITUDE_TARGET_TOPIC, ACTUATOR_OUTPUT_TOPIC, RATE_SETPOINT_TOPIC)
_MAV_FRAME_LOCAL_NED = 1  # common.xml MAV_FRAME
#: The bundled vehicle's ground truth (sim_vehicle.telemetry.build_ground_truth_odometry).
TRUTH_TOPIC = decoded_topic(Direction.RX, "ODOMETRY")


# --- MAVLink mode decoding ----------------------------------------------------------

MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
#: MAV_TYPEs that are not vehicles (GCS, onboard controller, gimbal, ADS-B, camera...).
_NON_VEHICLE_TYPES = frozenset({6, 18, 26, 27, 30, 31, 32, 33, 34, 36, 37, 38, 39, 40, 41, 42})



def decode_mode(autopilot: int, base_mode: int, custom_mode: int) -> str:
    """Human name of a HEARTBEAT's flight mode.

    PX4 (autopilot 12): ``main = (custom_mode >> 16) & 0xFF``, ``sub = (custom_mode >> 24)
    & 0xFF``; AUTO and POSCTL sub modes are joined with a dot (``AUTO.LOITER``).
    ArduPilot (autopilot 3): the ArduCopter mode number. Without CUSTOM_MODE_ENABLED in
    base_mode, or for an unknown number, ``"MODE(<custom_mode>)"``.
    """
    if not base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return f"MODE({custom_mode})"
    if autopilot == MAV_AUTOPILOT_PX4:
        main = (custom_mode >> 16) & 0xFF
        sub = (custom_mode >> 24) & 0xFF
        name = PX4_MAIN_MODES.get(main)
        if name is None:
            return f"MODE({custom_mode})"
        if main == 4:
            return f"AUTO.{PX4_AUTO_SUB_MODES.get(sub, str(sub))}" if sub else "AUTO"
        if main == 3 and sub:
            return f"POSCTL.{PX4_POSCTL_SUB_MODES.get(sub, str(sub))}"
        return name
    if autopilot == MAV_AUTOPILOT_ARDUPILOTMEGA:
        return ARDUCOPTER_MODES.get(custom_mode, f"MODE({custom_mode})")
    return f"MODE({custom_mode})"


# --- result types ---------------------------------------------------------------------


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True, slots=True)
class ModeSegment:
    """A stretch of constant vehicle mode and arming state (from HEARTBEATs).

    Attributes:
        start_host_s, end_host_s: host time line [s from log start]; the end is the next
            change, or the end of the log for the last segment.
        mode: decoded mode name (:func:`decode_mode`).
        armed: SAFETY_ARMED bit of base_mode.
        custom_mode, base_mode, system_status: raw HEARTBEAT fields.
        heartbeats: number of heartbeats in the segment.
        start_time_s, end_time_s: the same on vehicle time [s] (nan without control steps to
            map host time to vehicle time).
    """

    start_host_s: float
    end_host_s: float
    mode: str
    armed: bool
    custom_mode: int
    base_mode: int
    system_status: int
    heartbeats: int
    start_time_s: float = float("nan")
    end_time_s: float = float("nan")

    def to_dict(self) -> dict[str, object]:
        return {
            "start_time_s": self.start_time_s,
            "end_time_s": self.end_time_s,
            "start_host_s": self.start_host_s,
            "end_host_s": self.end_host_s,
            "mode": self.mode,
            "armed": self.armed,
            "custom_mode": self.custom_mode,
            "base_mode": self.base_mode,
            "system_status": self.system_status,
            "heartbeats": self.heartbeats,
        }


@dataclass(frozen=True, slots=True)
class PhaseSegment:
    """A run of consecutive control steps in one flight-plan phase.

    Attributes:
        phase: FlightPhase value ("preflight", "takeoff", "track", "recover", "hold", "land", "fallback").
        first_step, last_step: step numbers (inclusive).
        steps: number of steps.
        start_time_s, end_time_s: vehicle time of the first and last step [s].
        start_host_s, end_host_s: host time of the first and last setpoint [s from log start].
    """

    phase: str
    first_step: int
    last_step: int
    steps: int
    start_time_s: float
    end_time_s: float
    start_host_s: float
    end_host_s: float

    def to_dict(self) -> dict[str, object]:
        return {
            "phase": self.phase,
            "first_step": self.first_step,
            "last_step": self.last_step,
            "steps": self.steps,
            "start_time_s": self.start_time_s,
            "end_time_s": self.end_time_s,
            "start_host_s": self.start_host_s,
            "end_host_s": self.end_host_s,
        }


@dataclass(frozen=True, slots=True)
class LinkLoss:
    """Received-frame accounting for one MAVLink source.

    Attributes:
        sysid, compid: the source.
        received: frames received.
        lost: frames missing from the sequence numbers (sum of gaps modulo 256).
        loss_ratio: lost / (received + lost).
    """

    sysid: int
    compid: int
    received: int
    lost: int

    @property
    def loss_ratio(self) -> float:
        total = self.received + self.lost
        return self.lost / total if total else 0.0

    def to_dict(self) -> dict[str, object]:
        return {
            "sysid": self.sysid,
            "compid": self.compid,
            "received": self.received,
            "lost": self.lost,
            "loss_ratio": self.loss_ratio,
        }


@dataclass(frozen=True, slots=True)
class LoopTiming:
    """Control-loop timing on the host clock, over the flight (every phase but preflight;
    all steps when the log has only preflight steps).

    Attributes:
        latency_p50_ms, latency_p90_ms, latency_p99_ms, latency_max_ms, latency_mean_ms:
            state-received-to-setpoint-sent latency [ms] (percentiles by linear
            interpolation, numpy's default).
        compute_p50_ms, compute_p99_ms: controller compute time [ms].
        period_nominal_ms: nominal control period [ms] (1000 / rate from the metadata,
            else the median setpoint interval, see ``period_source``).
        period_source: "metadata" or "median".
        period_mean_ms: mean setpoint interval [ms].
        jitter_ms: standard deviation of the setpoint interval [ms].
        jitter_max_ms: largest |interval - nominal period| [ms].
        setpoint_gaps: control periods without a setpoint
            (:func:`ucfas_mav.core.metrics.setpoint_gaps`), on the control clock: the host
            clock in real time, the vehicle clock (state times) in lockstep; what
            ``ucfas-mav fly --json`` prints as ``setpoint_gaps``.
        period_clock: "host" or "vehicle", the clock ``setpoint_gaps`` used.
        longest_interval_ms: longest setpoint interval on the host clock [ms].
        steps: steps the timing was taken over (all but preflight, as ``ucfas-mav fly``).
        max_setpoint_gap_armed_ms: longest setpoint gap while armed on the host clock [ms]
            (:func:`ucfas_mav.core.metrics.longest_setpoint_gap`: the interval ending with
            the first setpoint after the ARM acknowledgement counts), what ``ucfas-mav fly
            --json`` prints under that name; NaN when the log has no armed step.
        max_setpoint_gap_phase: phase of the setpoint that ended it ("" when none).
    """

    latency_p50_ms: float
    latency_p90_ms: float
    latency_p99_ms: float
    latency_max_ms: float
    latency_mean_ms: float
    compute_p50_ms: float
    compute_p99_ms: float
    period_nominal_ms: float
    period_source: str
    period_mean_ms: float
    jitter_ms: float
    jitter_max_ms: float
    setpoint_gaps: int
    period_clock: str
    longest_interval_ms: float
    steps: int
    max_setpoint_gap_armed_ms: float = float("nan")
    max_setpoint_gap_phase: str = ""

    def to_dict(self) -> dict[str, object]:
        d = {k: getattr(self, k) for k in self.__slots__}  # type: ignore[attr-defined]
        d["timing_steps"] = d.pop("steps")
        return d


@dataclass(frozen=True)
class RunSeries:
    """Per-step time series of a run (numpy arrays, one row per step, in step order).

    Attributes:
        step: step numbers.
        phase: FlightPhase values (strings).
        time_s: vehicle time [s].
        host_s: setpoint-sent host time [s from log start].
        position_ned_m, reference_ned_m: flown and reference position (N, 3) [m].
        velocity_ned_mps, reference_velocity_ned_mps: flown and reference velocity (N, 3) [m/s].
        euler_rad: roll, pitch, yaw of FRD in NED (N, 3) [rad].
        rates_frd_radps: measured body rates (N, 3) [rad/s] (FRD).
        reference_yaw_rad: reference yaw (N,) [rad].
        reference_acceleration_ned_mps2: reference acceleration (N, 3) [m/s^2] (NED).
        thrust_n: commanded thrust (N,) [N]; torque_frd_nm: commanded torque (N, 3) [N m].
        limits: Limit bits (N,).
        latency_ms: state-to-setpoint latency (N,) [ms].
        setpoint_sent_ns, state_received_ns: host wall time of each setpoint and of its
            state (N,) [ns since epoch].
        compute_s: controller compute time (N,) [s].
    """

    step: np.ndarray
    phase: np.ndarray
    time_s: np.ndarray
    host_s: np.ndarray
    position_ned_m: np.ndarray
    reference_ned_m: np.ndarray
    euler_rad: np.ndarray
    reference_yaw_rad: np.ndarray
    reference_acceleration_ned_mps2: np.ndarray
    thrust_n: np.ndarray
    torque_frd_nm: np.ndarray
    limits: np.ndarray
    latency_ms: np.ndarray
    setpoint_sent_ns: np.ndarray
    state_received_ns: np.ndarray
    compute_s: np.ndarray
    velocity_ned_mps: np.ndarray
    reference_velocity_ned_mps: np.ndarray
    rates_frd_radps: np.ndarray
    state_host_s: np.ndarray

    def __len__(self) -> int:
        return int(self.step.size)

    def vehicle_time_of(self, host_s: np.ndarray | float) -> np.ndarray:
        """Vehicle time [s] of host times [s from log start]: linear between the steps'
        (state received, state's vehicle time) pairs, at host pace (slope 1) before the first
        and after the last step, never below 0; host time itself without steps."""
        h = np.asarray(host_s, dtype=float)
        hx, vx = self.state_host_s, self.time_s
        ok = np.isfinite(hx) & np.isfinite(vx)
        hx, vx = hx[ok], vx[ok]
        if hx.size == 0:
            return h.copy()
        if np.any(np.diff(hx) < 0):
            order = np.argsort(hx, kind="stable")
            hx, vx = hx[order], vx[order]
        v = np.interp(h, hx, vx)
        v = np.where(h < hx[0], vx[0] - (hx[0] - h), v)
        v = np.where(h > hx[-1], vx[-1] + (h - hx[-1]), v)
        return np.maximum(v, 0.0)

    def host_time_of(self, time_s: np.ndarray | float) -> np.ndarray:
        """Host time [s from log start] of vehicle times [s] (the inverse of
        :meth:`vehicle_time_of` where vehicle time advances)."""
        t = np.asarray(time_s, dtype=float)
        hx, vx = self.state_host_s, self.time_s
        ok = np.isfinite(hx) & np.isfinite(vx)
        hx, vx = hx[ok], vx[ok]
        if hx.size == 0:
            return t.copy()
        vx = np.maximum.accumulate(vx)
        h = np.interp(t, vx, hx)
        h = np.where(t < vx[0], hx[0] - (vx[0] - t), h)
        return np.where(t > vx[-1], hx[-1] + (t - vx[-1]), h)

    @property
    def saturated(self) -> np.ndarray:
        """Per step: any actuator limit (thrust or torque) clipped the command."""
        return (self.limits & SATURATION_MASK) != 0

    @property
    def tracking(self) -> np.ndarray:
        """Per step: the step belongs to the tracking phase."""
        return self.phase == TRACK_PHASE


@dataclass(frozen=True)
class VehicleReports:
    """What the vehicle reported doing with the setpoints, and the rate setpoints sent.

    Attributes:
        target_time_s: ATTITUDE_TARGET time_boot_ms [s, vehicle time] (M,).
        target_rates_frd_radps: body-rate setpoint the vehicle's controller used (M, 3) [rad/s].
        target_thrust: its normalised thrust setpoint (M,) [0..1].
        target_type_mask: ATTITUDE_TARGET type_mask (M,).
        output_time_s: ACTUATOR_OUTPUT_STATUS time_usec [s, vehicle time] (K,).
        outputs: actuator outputs (K, active) in the autopilot's units (the bundled vehicle
            and PX4's normalised motors: 0..1); NaN past a message's ``active`` count.
        sent_time_s: SET_ATTITUDE_TARGET time_boot_ms [s, vehicle time of the state answered] (S,).
        sent_rates_frd_radps: body rates the bridge sent (S, 3) [rad/s].
        sent_thrust: normalised thrust the bridge sent (S,) [0..1].
    """

    target_time_s: np.ndarray
    target_rates_frd_radps: np.ndarray
    target_thrust: np.ndarray
    target_type_mask: np.ndarray
    output_time_s: np.ndarray
    outputs: np.ndarray
    sent_time_s: np.ndarray
    sent_rates_frd_radps: np.ndarray
    sent_thrust: np.ndarray

    @property
    def outputs_normalised(self) -> bool:
        """Every output lies in 0..1 (the bundled vehicle, PX4's normalised motor outputs)."""
        finite = self.outputs[np.isfinite(self.outputs)]
        return bool(finite.size) and finite.min() >= -1e-6 and finite.max() <= 1.0 + 1e-6

    @property
    def motors_saturated(self) -> np.ndarray:
        """Per ACTUATOR_OUTPUT_STATUS: a motor at full output (>= 0.999), or one at zero
        (<= 0.001) while another spins; all False when the outputs are not normalised (PWM
        and the like: their range is the autopilot's configuration, not in the log)."""
        o = self.outputs
        if o.size == 0 or not self.outputs_normalised:
            return np.zeros(o.shape[0], dtype=bool)
        o = np.where(np.isfinite(o), o, 0.5)
        high = np.any(o >= 1.0 - 1e-3, axis=1)
        low = np.any(o <= 1e-3, axis=1) & np.any(o > 1e-3, axis=1)
        return high | low


def _vehicle_reports(messages: dict[str, list[tuple[int, object]]]) -> VehicleReports:
    def rows(topic: str, fn: Callable[[dict], tuple]) -> list[tuple]:
        out = []
        for _, m in messages.get(topic, ()):
            try:
                out.append(fn(m))  # type: ignore[arg-type]
            except (KeyError, TypeError, ValueError, IndexError):
                continue
        return out

    def att(m: dict) -> tuple:
        return (float(m["time_boot_ms"]) * 1e-3, float(m["body_roll_rate"]), float(m["body_pitch_rate"]),
                float(m["body_yaw_rate"]), float(m["thrust"]), int(m["type_mask"]))

    def out(m: dict) -> tuple:
        active = max(0, min(32, int(m["active"])))
        vals = [float(v) for v in m["actuator"][:active]]
        return (float(m["time_usec"]) * 1e-6, vals)

    a = np.array(rows(ATTITUDE_TARGET_TOPIC, att), dtype=float).reshape(-1, 6)
    sent = np.array(rows(RATE_SETPOINT_TOPIC, att), dtype=float).reshape(-1, 6)
    o = rows(ACTUATOR_OUTPUT_TOPIC, out)
    width = max((len(v) for _, v in o), default=0)
    outputs = np.full((len(o), width), np.nan)
    for i, (_, v) in enumerate(o):
        outputs[i, : len(v)] = v
    a = a[np.argsort(a[:, 0], kind="stable")]
    sent = sent[np.argsort(sent[:, 0], kind="stable")]
    ot = np.array([t for t, _ in o], dtype=float)
    order = np.argsort(ot, kind="stable")
    return VehicleReports(
        target_time_s=a[:, 0], target_rates_frd_radps=a[:, 1:4], target_thrust=a[:, 4],
        target_type_mask=a[:, 5].astype(np.int64), output_time_s=ot[order], outputs=outputs[order],
        sent_time_s=sent[:, 0], sent_rates_frd_radps=sent[:, 1:4], sent_thrust=sent[:, 4],
    )


@dataclass(frozen=True)
class RunAnalysis:
    """Everything :func:`analyze` found in one log.

    Attributes:
        path: the log file.
        metadata: the "run" metadata record (str -> str; JSON blobs left as text).
        tracking: tracking metrics over the tracking phase after ``settle_s`` (None when
            the log has fewer than two finite tracking steps).
        tracking_phase: the phase the tracking statistics use ("track").
        saturated_total_s: time with an actuator limit active over all steps [s].
        thrust_max_n: largest commanded thrust in the tracking window [N] (nan if none).
        torque_max_nm: largest commanded torque norm in the tracking window [N m].
        timing: loop timing (None without steps).
        loss: received-frame accounting per MAVLink source.
        modes: vehicle mode and arming timeline, from the heartbeats the bridge believed
            (its heartbeat gate's verdicts, ``/ucfas/heartbeat_believed``; every heartbeat of
            the vehicle's ids in a log without them).
        refused_modes: the same of the heartbeats with the vehicle's ids the bridge refused
            (a spoofer's, a router's echo): not the vehicle's mode, shown apart.
        refused_heartbeats: how many heartbeats of the vehicle's ids were refused.
        heartbeat_verdicts: the log records the gate's verdicts (False: an older log, whose
            timeline takes every heartbeat of the vehicle's ids).
        vehicle: (sysid, compid) whose heartbeats made the timeline, or None.
        autopilot: MAV_AUTOPILOT of the vehicle's heartbeats, or None.
        phases: flight-plan phase segments.
        steps: number of control steps.
        duration_s: log duration on the host clock [s].
        messages: total messages in the log.
        topics: messages per topic.
        finished: the file has its Data End record (the recorder finished it); False for a
            recording that was killed or is still being written.
        truncated: the file ends inside a record (unfinished or killed recording).
        corrupt_chunks: chunks that could not be decompressed or parsed.
        decode_errors: wanted messages whose JSON could not be decoded.
        nonfinite_steps: steps with a non-finite number in state, reference or command
            (left out of the tracking statistics).
        series: per-step time series for plots (not in :meth:`to_dict`).
        reports: the vehicle's ATTITUDE_TARGET and ACTUATOR_OUTPUT_STATUS, the rate setpoints
            sent (not in :meth:`to_dict`).
        log_time_clock: the clock of the log's MCAP log times, "vehicle" (lockstep logs) or
            "host"; host times here come from publish times, which are the host's in both.
        analysis_s: wall time the analysis took [s].
    """

    path: Path
    metadata: dict[str, str]
    tracking: TrackingMetrics | None
    tracking_phase: str
    saturated_total_s: float
    thrust_max_n: float
    torque_max_nm: float
    timing: LoopTiming | None
    loss: tuple[LinkLoss, ...]
    modes: tuple[ModeSegment, ...]
    vehicle: tuple[int, int] | None
    autopilot: int | None
    phases: tuple[PhaseSegment, ...]
    steps: int
    duration_s: float
    messages: int
    topics: dict[str, int]
    finished: bool
    truncated: bool
    corrupt_chunks: int
    decode_errors: int
    nonfinite_steps: int
    series: RunSeries = field(repr=False)
    refused_modes: tuple[ModeSegment, ...] = ()
    refused_heartbeats: int = 0
    heartbeat_verdicts: bool = False
    reports: VehicleReports | None = field(default=None, repr=False)
    log_time_clock: str = "host"
    analysis_s: float = 0.0

    @property
    def end_time_s(self) -> float:
        """Vehicle time of the end of the log [s]."""
        return float(self.series.vehicle_time_of(self.duration_s))

    @property
    def messages_lost(self) -> int:
        """Received frames missing from the sequence numbers, all sources."""
        return sum(s.lost for s in self.loss)

    @property
    def messages_rejected(self) -> int:
        """Bytes the bridge's MAVLink parser rejected (bad CRC, bad signature, garbage), as
        recorded on ``/mavlink/rejected``."""
        return int(self.topics.get(REJECTED_TOPIC, 0))

    @property
    def messages_received(self) -> int:
        """Received frames, all sources."""
        return sum(s.received for s in self.loss)

    @property
    def messages_per_s(self) -> float:
        """Analysis throughput [messages / s of wall time]."""
        return self.messages / self.analysis_s if self.analysis_s > 0 else float("nan")

    def to_dict(self) -> dict[str, object]:
        """JSON-ready metrics (strict JSON: non-finite numbers become null).

        The tracking keys are :meth:`TrackingMetrics.to_dict`'s at the top level
        (``position_rms_m``, ``position_max_m``, ``axis_rms_m`` [north, east, down],
        ``axis_max_m``, ``yaw_rms_rad``, ``yaw_max_rad``, ``saturated_s``, ``settle_s``,
        ``duration_s`` (tracking phase), ``samples``, ``effort_*``), as
        ``ucfas-mav fly --json`` prints them; loop timing keys (``latency_p50_ms`` ...)
        are at the top level too.
        """
        names = ("position_rms_m", "position_max_m", "axis_rms_m", "axis_max_m", "yaw_rms_rad",
                 "yaw_max_rad", "saturated_s", "settle_s", "duration_s", "samples",
                 "effort_thrust_n_rms", "effort_torque_nm_rms")
        d: dict[str, object] = {"log": str(self.path)}
        if self.tracking is not None:
            d.update(self.tracking.to_dict())
        else:
            d.update(dict.fromkeys(names))
        d["track_samples"] = d["samples"]  # the name ``ucfas-mav fly --json`` uses
        d["tracking_phase"] = self.tracking_phase
        d["saturated_total_s"] = self.saturated_total_s
        d["thrust_max_n"] = self.thrust_max_n
        d["torque_max_nm"] = self.torque_max_nm
        if self.timing is not None:
            d.update(self.timing.to_dict())
        else:  # the same keys, null
            names = [k for k in LoopTiming.__slots__ if k != "steps"]  # type: ignore[attr-defined]
            d.update(dict.fromkeys([*names, "timing_steps"]))
        d["messages_received"] = self.messages_received
        d["messages_lost"] = self.messages_lost
        total = self.messages_received + self.messages_lost
        d["loss_ratio"] = self.messages_lost / total if total else 0.0
        d["messages_rejected"] = self.messages_rejected
        d["loss"] = [s.to_dict() for s in self.loss]
        d["vehicle"] = list(self.vehicle) if self.vehicle else None
        d["autopilot"] = self.autopilot
        d["modes"] = [m.to_dict() for m in self.modes]
        d["heartbeat_verdicts"] = self.heartbeat_verdicts
        d["refused_heartbeats"] = self.refused_heartbeats
        d["refused_modes"] = [m.to_dict() for m in self.refused_modes]
        d["phases"] = [p.to_dict() for p in self.phases]
        d["steps"] = self.steps
        d["log_duration_s"] = self.duration_s
        d["messages"] = self.messages
        d["topics"] = dict(self.topics)
        d["log_time_clock"] = self.log_time_clock
        d["finished"] = self.finished
        d["truncated"] = self.truncated
        d["corrupt_chunks"] = self.corrupt_chunks
        d["decode_errors"] = self.decode_errors
        d["nonfinite_steps"] = self.nonfinite_steps
        d["analysis_s"] = self.analysis_s
        d["metadata"] = dict(self.metadata)
        return strict_json(d)  # type: ignore[return-value]


# --- vectorised statistics -------------------------------------------------------------


def message_loss(sysid: np.ndarray, compid: np.ndarray, seq: np.ndarray) -> tuple[LinkLoss, ...]:
    """Lost frames per (sysid, compid) from received sequence numbers, in arrival order.

    For each source, every step from one sequence number to the next that is not +1
    modulo 256 counts ``(seq - previous - 1) mod 256`` lost frames (pymavlink's
    ``mav_loss``). A duplicate or reordered frame thus counts as a wrap of 255.
    """
    sysid = np.asarray(sysid, dtype=np.int64)
    compid = np.asarray(compid, dtype=np.int64)
    seq = np.asarray(seq, dtype=np.int64)
    if sysid.size == 0:
        return ()
    key = sysid * 256 + compid
    order = np.argsort(key, kind="stable")
    k = key[order]
    s = seq[order]
    gaps = (s[1:] - s[:-1] - 1) % 256
    same = k[1:] == k[:-1]
    gaps = np.where(same, gaps, 0)
    starts = np.flatnonzero(np.r_[True, ~same])
    ends = np.r_[starts[1:], k.size]
    cum = np.r_[0, np.cumsum(gaps)]
    out = []
    for a, b in zip(starts, ends):
        lost = int(cum[b - 1] - cum[a])
        out.append(LinkLoss(sysid=int(k[a] // 256), compid=int(k[a] % 256), received=int(b - a), lost=lost))
    return tuple(out)


def loop_timing(
    state_received_ns: np.ndarray,
    setpoint_sent_ns: np.ndarray,
    *,
    compute_s: np.ndarray | None = None,
    nominal_period_s: float | None = None,
    vehicle_time_s: np.ndarray | None = None,
    lockstep: bool = False,
) -> LoopTiming:
    """Latency percentiles, setpoint period jitter and setpoint gaps.

    Args:
        state_received_ns, setpoint_sent_ns: host wall times per step [ns], in step order.
        compute_s: controller compute time per step [s].
        nominal_period_s: the control period the run asked for [s]; None: the median
            interval on the control clock.
        vehicle_time_s: vehicle time of each step's state [s]; with ``lockstep`` the
            setpoint gaps are counted on it (the vehicle clock paces a lockstep loop, the
            host clock does not).
        lockstep: the run was flown in lockstep.
    """
    rx = np.asarray(state_received_ns, dtype=np.int64)
    tx = np.asarray(setpoint_sent_ns, dtype=np.int64)
    if rx.size == 0:
        raise ValueError("no steps")
    # seconds first, percentiles, then ms: the very operations of ``ucfas-mav fly``, same bits
    lat_s = (tx - rx).astype(np.float64) * 1e-9
    p50, p90, p99, pmax = (float(v) * 1e3 for v in np.percentile(lat_s, [50.0, 90.0, 99.0, 100.0]))
    lat_ms = lat_s * 1e3
    if compute_s is not None and np.size(compute_s):
        c50, c99 = (float(v) * 1e3 for v in np.percentile(np.asarray(compute_s, dtype=float), [50.0, 99.0]))
    else:
        c50 = c99 = float("nan")
    host_ms = np.diff(tx).astype(np.float64) * 1e-6
    clock = "host"
    control_s = np.diff(tx).astype(np.float64) * 1e-9  # the very intervals ``ucfas-mav fly`` sums
    if lockstep and vehicle_time_s is not None:
        clock = "vehicle"
        control_s = np.diff(np.asarray(vehicle_time_s, dtype=float))
        control_s = control_s[np.isfinite(control_s)]
    source = "metadata"
    if nominal_period_s is None or not (math.isfinite(nominal_period_s) and nominal_period_s > 0):
        source = "median"
        nominal_s = float(np.median(control_s)) if control_s.size else float("nan")
    else:
        nominal_s = float(nominal_period_s)
    nominal_ms = nominal_s * 1e3
    gaps = setpoint_gaps(control_s, nominal_s) if control_s.size else 0
    if host_ms.size:
        mean_ms = float(host_ms.mean())
        jitter = float(host_ms.std())
        jitter_max = float(np.abs(host_ms - nominal_ms).max())
        longest = float(host_ms.max())
    else:
        mean_ms = jitter = jitter_max = longest = float("nan")
    return LoopTiming(
        latency_p50_ms=p50,
        latency_p90_ms=p90,
        latency_p99_ms=p99,
        latency_max_ms=pmax,
        latency_mean_ms=float(lat_ms.mean()),
        compute_p50_ms=c50,
        compute_p99_ms=c99,
        period_nominal_ms=nominal_ms,
        period_source=source,
        period_mean_ms=mean_ms,
        jitter_ms=jitter,
        jitter_max_ms=jitter_max,
        setpoint_gaps=gaps,
        period_clock=clock,
        longest_interval_ms=longest,
        steps=int(rx.size),
    )


def mode_timeline(
    host_s: np.ndarray,
    autopilot: int,
    base_mode: np.ndarray,
    custom_mode: np.ndarray,
    system_status: np.ndarray,
    *,
    end_host_s: float | None = None,
) -> tuple[ModeSegment, ...]:
    """Segments of constant (mode, armed) from one vehicle's heartbeats, in time order.

    A segment ends where the next one starts; the last one at ``end_host_s`` (the end of the
    log; default: its last heartbeat).
    """
    t = np.asarray(host_s, dtype=float)
    if t.size == 0:
        return ()
    bm = np.asarray(base_mode, dtype=np.int64)
    cm = np.asarray(custom_mode, dtype=np.int64)
    ss = np.asarray(system_status, dtype=np.int64)
    armed = (bm & MAV_MODE_FLAG_SAFETY_ARMED) != 0
    # the mode identity: custom_mode when CUSTOM_MODE_ENABLED, else -1 (unknown)
    ident = np.where(bm & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, cm, -1 - cm)
    change = np.r_[True, (ident[1:] != ident[:-1]) | (armed[1:] != armed[:-1])]
    starts = np.flatnonzero(change)
    ends = np.r_[starts[1:], t.size]
    segs = []
    for i, (a, b) in enumerate(zip(starts, ends)):
        end_t = float(t[b]) if b < t.size else max(float(t[b - 1]), end_host_s or -math.inf)
        segs.append(
            ModeSegment(
                start_host_s=float(t[a]),
                end_host_s=end_t,
                mode=decode_mode(autopilot, int(bm[a]), int(cm[a])),
                armed=bool(armed[a]),
                custom_mode=int(cm[a]),
                base_mode=int(bm[a]),
                system_status=int(ss[b - 1]) if i == len(starts) - 1 else int(ss[a]),
                heartbeats=int(b - a),
            )
        )
    return tuple(segs)


def phase_segments(
    step: np.ndarray, phase: np.ndarray, time_s: np.ndarray, host_s: np.ndarray
) -> tuple[PhaseSegment, ...]:
    """Runs of consecutive steps with the same phase (arrays in step order)."""
    ph = np.asarray(phase)
    if ph.size == 0:
        return ()
    change = np.r_[True, ph[1:] != ph[:-1]]
    starts = np.flatnonzero(change)
    ends = np.r_[starts[1:], ph.size] - 1
    return tuple(
        PhaseSegment(
            phase=str(ph[a]),
            first_step=int(step[a]),
            last_step=int(step[b]),
            steps=int(b - a + 1),
            start_time_s=float(time_s[a]),
            end_time_s=float(time_s[b]),
            start_host_s=float(host_s[a]),
            end_host_s=float(host_s[b]),
        )
        for a, b in zip(starts, ends)
    )


# --- decoding the wanted topics ---------------------------------------------------------


def _decode_batch(datas: list[bytes]) -> tuple[list[object], int]:
    """Decode JSON messages, one ``json.loads`` for the batch; falls back per message."""
    try:
        return json.loads(b"[" + b",".join(datas) + b"]"), 0
    except (ValueError, UnicodeDecodeError):
        out = []
        bad = 0
        for d in datas:
            try:
                out.append(json.loads(d))
            except (ValueError, UnicodeDecodeError):
                bad += 1
        return out, bad


#: Start of a ``/mavlink/raw`` message as the recorder writes it (compact JSON, key order fixed).
_RAW_HEAD = re.compile(
    rb'^\{"dir":"(rx|tx)","msgid":-?\d+,"name":"[A-Za-z0-9_]*","sysid":(\d+),"compid":(\d+),"seq":(\d+)[,}]',
    re.MULTILINE,
)


_N = rb"([^,}\n]*)"  # a captured scalar (validated by the float conversion)
_X = rb"[^,}\n]*"  # a skipped scalar
_E = rb"[^,\]\n]*"  # an array element
_V3 = rb"\[(" + _E + b"," + _E + b"," + _E + rb")\]"  # a captured array of exactly 3 scalars
_V3X = rb"\[" + _E + b"," + _E + b"," + _E + rb"\]"  # a skipped one
#: The fields analysis needs from a ``/ucfas/step`` message in the recorder's exact compact
#: layout (``ucfas_mav.log.recorder.step_to_dict`` key order); the timing object must end the
#: message. Groups: step, phase, state time, position, euler, reference position,
#: velocity, rates, reference velocity, reference acceleration, reference yaw, thrust,
#: torque, limits, state_received_ns, setpoint_sent_ns, compute_s.
_STEP_FIELDS = re.compile(
    rb'^\{"step":(\d+),"phase":"([a-z_]+)","time_s":' + _X
    + rb',"state":\{"time_s":' + _N + rb',"position_ned_m":' + _V3 + rb',"velocity_ned_mps":' + _V3
    + rb',"euler_rad":' + _V3 + rb',"rates_frd_radps":' + _V3
    + rb'\},"reference":\{"time_s":' + _X + rb',"position_ned_m":' + _V3 + rb',"velocity_ned_mps":' + _V3
    + rb',"acceleration_ned_mps2":' + _V3 + rb',"jerk_ned_mps3":' + _V3X + rb',"snap_ned_mps4":' + _V3X
    + rb',"yaw_rad":' + _N + rb',"yaw_rate_radps":' + _X + rb',"yaw_accel_radps2":' + _X
    + rb'\},"command":\{"thrust_n":' + _N + rb',"torque_frd_nm":' + _V3
    + rb'\},"limits":(\d+),.*,"timing":\{"state_received_ns":(-?\d+),"setpoint_sent_ns":(-?\d+)'
    + rb',"latency_s":' + _X + rb',"compute_s":' + _N + rb',"state_age_s":' + _X + rb"\}\}$",
    re.MULTILINE,
)
#: Use the regex fast paths for the recorder's own layout (tests switch them off to compare).
FAST_PATHS = True


def _floats(column: tuple[bytes, ...], width: int = 1) -> np.ndarray:
    """JSON numbers (``"NaN"``, ``"Infinity"``, ``"-Infinity"`` included) to floats.

    ``width`` > 1: each item is a flat array of that many numbers (``_V3`` guarantees the
    count per item); result (n, width). One ``orjson.loads`` for the column (correctly
    rounded, as ``float()``); raises ValueError for anything but numbers and those strings.
    """
    joined = b",".join(column)
    if b"null" in joined or b"true" in joined or b"false" in joined:
        raise ValueError("not a number")
    try:
        values = np.array(orjson.loads(b"[" + joined + b"]"), dtype=float)
    except TypeError as exc:  # an object among the numbers
        raise ValueError(str(exc)) from None
    if values.ndim != 1 or values.size != len(column) * width:
        raise ValueError("wrong number of values")
    return values.reshape(-1, width) if width > 1 else values


def _ints(column: tuple[bytes, ...]) -> np.ndarray:
    """Decimal integers (``\\d+`` or ``-?\\d+`` captures) to int64, one ``orjson.loads``."""
    try:
        values = np.array(orjson.loads(b"[" + b",".join(column) + b"]"), dtype=np.int64)
    except (OverflowError, TypeError) as exc:  # beyond int64
        raise ValueError(str(exc)) from None
    if values.ndim != 1 or values.size != len(column):
        raise ValueError("wrong number of values")
    return values


#: Per-step columns the collector keeps, in this order (one numpy array each per chunk).
_STEP_COLUMNS = ("step", "phase", "time_s", "position_ned_m", "euler_rad", "reference_ned_m",
                 "reference_yaw_rad", "thrust_n", "torque_frd_nm", "limits", "state_received_ns",
                 "setpoint_sent_ns", "compute_s", "reference_acceleration_ned_mps2", "velocity_ned_mps",
                 "reference_velocity_ned_mps", "rates_frd_radps")
_STEP_VECTORS = ("position_ned_m", "euler_rad", "reference_ned_m", "torque_frd_nm",
                 "reference_acceleration_ned_mps2", "velocity_ned_mps", "reference_velocity_ned_mps",
                 "rates_frd_radps")


class _Collector:
    """Columns of the wanted topics, filled chunk by chunk as numpy arrays (8 bytes a
    number: an hour at 250 Hz stays in tens of megabytes)."""

    def __init__(self) -> None:
        self.decode_errors = 0
        self.step_parts: list[tuple[np.ndarray, ...]] = []  # one tuple of _STEP_COLUMNS per chunk
        self.raw_parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # rx sysid, compid, seq
        # heartbeats: (host time, sysid, compid, type, autopilot, base_mode, custom_mode, system_status, seq)
        self.heartbeats: list[tuple[int, int, int, int, int, int, int, int, int]] = []
        # the heartbeats the bridge believed, (host time, seq); None: the log does not say
        self.believed: set[tuple[int, int]] | None = None
        # ground truth: (sysid, compid, frame_id, time_usec, x, y, z)
        self.truth: list[tuple[int, int, int, int, float, float, float]] = []
        # decoded messages of MESSAGE_TOPICS with their log times
        self.messages: dict[str, list[tuple[int, object]]] = {}

    def __call__(self, topic: str, log_times: list[int] | None, datas: list[bytes]) -> None:
        if FAST_PATHS and topic == RAW_TOPIC and self._raw_fast(datas):
            return
        if FAST_PATHS and topic == STEP_TOPIC and self._steps_fast(datas):
            return
        msgs, bad = _decode_batch(datas)
        self.decode_errors += bad
        if topic == STEP_TOPIC:
            self._steps(msgs)
        elif topic == RAW_TOPIC:
            self._raw(msgs)
        elif topic == TRUTH_TOPIC:
            self._truth(msgs)
        elif log_times is None:
            return
        elif bad:  # cannot pair log times with messages after a decode failure: decode one by one
            for t, d in zip(log_times, datas):
                try:
                    one = json.loads(d)
                except (ValueError, UnicodeDecodeError):
                    continue
                self._timed(topic, [t], [one])
        else:
            self._timed(topic, log_times, msgs)

    def _timed(self, topic: str, log_times: list[int], msgs: list[object]) -> None:
        if topic in HEARTBEAT_TOPICS:
            self._heartbeats(log_times, msgs)
        elif topic == TOPIC_HEARTBEAT_BELIEVED:
            believed = self.believed = self.believed if self.believed is not None else set()
            for t, m in zip(log_times, msgs):
                try:
                    believed.add((int(t), int(m["seq"])))  # type: ignore[index]
                except (KeyError, TypeError, ValueError):
                    self.decode_errors += 1
        else:
            self.messages.setdefault(topic, []).extend(zip(log_times, msgs))

    def _steps(self, msgs: Iterable[object]) -> None:
        rows = []
        for m in msgs:
            try:
                st = m["state"]  # type: ignore[index]
                rf = m["reference"]  # type: ignore[index]
                cmd = m["command"]  # type: ignore[index]
                tm = m["timing"]  # type: ignore[index]
                row = (
                    int(m["step"]), str(m["phase"]), float(st["time_s"]),  # type: ignore[index]
                    [float(v) for v in st["position_ned_m"]], [float(v) for v in st["euler_rad"]],
                    [float(v) for v in rf["position_ned_m"]], float(rf["yaw_rad"]),
                    float(cmd["thrust_n"]), [float(v) for v in cmd["torque_frd_nm"]],
                    int(m["limits"]),  # type: ignore[index]
                    int(tm["state_received_ns"]), int(tm["setpoint_sent_ns"]), float(tm["compute_s"]),
                    [float(v) for v in rf["acceleration_ned_mps2"]],
                    [float(v) for v in st["velocity_ned_mps"]], [float(v) for v in rf["velocity_ned_mps"]],
                    [float(v) for v in st["rates_frd_radps"]],
                )
                if any(len(row[i]) != 3 for i in (3, 4, 5, 8, 13, 14, 15, 16)):
                    raise ValueError("vector of wrong length")
            except (KeyError, TypeError, ValueError):
                self.decode_errors += 1
                continue
            rows.append(row)
        if not rows:
            return
        c = list(zip(*rows))
        self.step_parts.append((
            np.array(c[0], dtype=np.int64), np.array(c[1], dtype=str), np.array(c[2], dtype=float),
            np.array(c[3], dtype=float).reshape(-1, 3), np.array(c[4], dtype=float).reshape(-1, 3),
            np.array(c[5], dtype=float).reshape(-1, 3), np.array(c[6], dtype=float),
            np.array(c[7], dtype=float), np.array(c[8], dtype=float).reshape(-1, 3),
            np.array(c[9], dtype=np.int64), np.array(c[10], dtype=np.int64), np.array(c[11], dtype=np.int64),
            np.array(c[12], dtype=float), np.array(c[13], dtype=float).reshape(-1, 3),
            np.array(c[14], dtype=float).reshape(-1, 3), np.array(c[15], dtype=float).reshape(-1, 3),
            np.array(c[16], dtype=float).reshape(-1, 3),
        ))

    def _steps_fast(self, datas: list[bytes]) -> bool:
        """Step fields by one regex over the batch when every message has the recorder's
        exact layout (one match per message, every value converts); False (nothing
        taken) otherwise."""
        lines = b"\n".join(datas)  # compact JSON holds no raw newline
        found = _STEP_FIELDS.findall(lines)
        if len(found) != len(datas) or lines.count(b"\n") != len(datas) - 1:
            return False
        c = list(zip(*found))
        try:
            # groups: 0 step, 1 phase, 2 time, 3 pos, 4 vel, 5 euler, 6 rates, 7 ref pos, 8 ref vel,
            # 9 ref acc, 10 ref yaw, 11 thrust, 12 torque, 13 limits, 14 rx, 15 tx, 16 compute
            part = (
                _ints(c[0]), np.array(c[1], dtype=bytes).astype(str), _floats(c[2]), _floats(c[3], 3),
                _floats(c[5], 3), _floats(c[7], 3), _floats(c[10]), _floats(c[11]), _floats(c[12], 3),
                _ints(c[13]), _ints(c[14]), _ints(c[15]), _floats(c[16]), _floats(c[9], 3),
                _floats(c[4], 3), _floats(c[8], 3), _floats(c[6], 3),
            )
        except ValueError:
            return False
        self.step_parts.append(part)
        return True

    def _raw_fast(self, datas: list[bytes]) -> bool:
        """Header fields of raw frames by one regex over the batch, when every message has the
        recorder's exact compact layout (one match per message, anchored at its start);
        False (nothing taken) otherwise, and the caller decodes the JSON."""
        lines = b"\n".join(datas)
        found = _RAW_HEAD.findall(lines)
        if len(found) != len(datas) or lines.count(b"\n") != len(datas) - 1:
            return False
        c = list(zip(*found))
        direction = np.array(c[0], dtype=bytes)
        try:
            sysid, compid, seq = _ints(c[1]), _ints(c[2]), _ints(c[3])
        except ValueError:  # not JSON integers (leading zeros, ...): the caller decodes the JSON
            return False
        keep = (direction == b"rx") & ((sysid != 0) | (compid != 0))  # 0/0: header not parsed
        self.raw_parts.append((sysid[keep], compid[keep], seq[keep]))
        return True

    def _raw(self, msgs: Iterable[object]) -> None:
        rows = []
        for m in msgs:
            try:
                if m["dir"] != "rx":  # type: ignore[index]
                    continue
                s, c, q = int(m["sysid"]), int(m["compid"]), int(m["seq"])  # type: ignore[index]
            except (KeyError, TypeError, ValueError):
                self.decode_errors += 1
                continue
            if s == 0 and c == 0:  # the recorder could not parse the frame's header
                continue
            rows.append((s, c, q))
        if rows:
            arr = np.array(rows, dtype=np.int64)
            self.raw_parts.append((arr[:, 0], arr[:, 1], arr[:, 2]))

    def raw_columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Received frames' sysid, compid, seq in file order."""
        if not self.raw_parts:
            empty = np.zeros(0, dtype=np.int64)
            return empty, empty, empty
        return tuple(np.concatenate(col) for col in zip(*self.raw_parts))  # type: ignore[return-value]

    def _truth(self, msgs: Iterable[object]) -> None:
        for m in msgs:
            try:
                row = (
                    int(m["_sysid"]), int(m["_compid"]), int(m["frame_id"]),  # type: ignore[index]
                    int(m["time_usec"]), decode_float(m["x"]), decode_float(m["y"]),  # type: ignore[index]
                    decode_float(m["z"]),  # type: ignore[index]
                )
            except (KeyError, TypeError, ValueError):
                self.decode_errors += 1
                continue
            self.truth.append(row)

    def _heartbeats(self, log_times: list[int], msgs: list[object]) -> None:
        for t, m in zip(log_times, msgs):
            try:
                row = (
                    int(t), int(m["_sysid"]), int(m["_compid"]), int(m["type"]),  # type: ignore[index]
                    int(m["autopilot"]), int(m["base_mode"]), int(m["custom_mode"]),  # type: ignore[index]
                    int(m["system_status"]), int(m.get("_seq", -1)),  # type: ignore[union-attr, index]
                )
            except (KeyError, TypeError, ValueError):
                self.decode_errors += 1
                continue
            self.heartbeats.append(row)


def _wanted(topic: str) -> bool:
    return (topic in (STEP_TOPIC, RAW_TOPIC, TRUTH_TOPIC, TOPIC_HEARTBEAT_BELIEVED)
            or topic in HEARTBEAT_TOPICS or topic in MESSAGE_TOPICS)


def _wants_times(topic: str) -> bool:
    return topic in HEARTBEAT_TOPICS or topic in MESSAGE_TOPICS or topic == TOPIC_HEARTBEAT_BELIEVED


def _true_positions(c: _Collector, metadata: dict[str, str], vehicle: tuple[int, int] | None,
                    time_s: np.ndarray) -> np.ndarray | None:
    """True positions at ``time_s`` from the bundled vehicle's ground-truth ODOMETRY
    (metadata ``vehicle`` "sim", from the vehicle's own ids, LOCAL_NED); None without."""
    if metadata.get("vehicle") != "sim" or not c.truth:
        return None
    rows = [r for r in c.truth if r[2] == _MAV_FRAME_LOCAL_NED
            and (vehicle is None or (r[0], r[1]) == vehicle)]
    if not rows:
        return None
    arr = np.array([r[3:] for r in rows], dtype=float)
    return truth_at(time_s, arr[:, 0] * 1e-6, arr[:, 1:4])


def _nominal_period_s(metadata: dict[str, str]) -> float | None:
    """The control period the run asked for: ``extra.period_us`` of the "run" metadata (the
    integer period the bridge ran at), else 1 / ``rate_hz``; None when neither is there."""
    for raw, scale in ((_extra(metadata).get("period_us", ""), 1e-6), (metadata.get("rate_hz", ""), None)):
        try:
            value = float(raw)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            continue
        if math.isfinite(value) and value > 0:
            return value * scale if scale else 1.0 / value
    return None


def _extra(metadata: dict[str, str]) -> dict[str, object]:
    try:
        extra = json.loads(metadata.get("extra", "{}"))
    except ValueError:
        return {}
    return extra if isinstance(extra, dict) else {}


def _lockstep(metadata: dict[str, str]) -> bool:
    """The run was flown in lockstep (metadata ``extra.lockstep``, as ``ucfas-mav fly`` writes)."""
    value = metadata.get("lockstep", _extra(metadata).get("lockstep", ""))
    return str(value).strip().lower() in ("true", "1", "yes")


def _busiest_source(rows: np.ndarray) -> int:
    """``sysid * 256 + compid`` of the source with the most heartbeat rows in ``rows``."""
    keys, counts = np.unique(rows[:, 1] * 256 + rows[:, 2], return_counts=True)
    return int(keys[np.argmax(counts)])


def _vehicle_heartbeats(rows: list[tuple[int, ...]]) -> tuple[tuple[int, int] | None, int | None, np.ndarray]:
    """Pick the vehicle among heartbeat sources: a real autopilot, not a GCS/companion.

    Returns (sysid, compid), its autopilot, and its rows (array, log time order).
    """
    if not rows:
        return None, None, np.zeros((0, 9), dtype=np.int64)
    arr = np.array(rows, dtype=np.int64)
    is_vehicle = (arr[:, 4] != MAV_AUTOPILOT_INVALID) & ~np.isin(arr[:, 3], list(_NON_VEHICLE_TYPES))
    cand = arr[is_vehicle]
    if cand.size == 0:
        return None, None, np.zeros((0, 9), dtype=np.int64)
    best = _busiest_source(cand)
    sel = cand[(cand[:, 1] * 256 + cand[:, 2]) == best]
    sel = sel[np.argsort(sel[:, 0], kind="stable")]
    autopilot = int(np.bincount(sel[:, 4]).argmax())
    return (best // 256, best % 256), autopilot, sel


def _believed_heartbeats(
    c: _Collector,
) -> tuple[tuple[int, int] | None, int | None, np.ndarray, np.ndarray]:
    """The vehicle, its autopilot, the heartbeats of its ids the bridge believed and those
    it refused (arrays, time order). With the gate's verdicts in the log the vehicle is the
    one whose heartbeats were believed and the refused are the rest of its ids'; without
    (older logs, another recorder) every heartbeat of :func:`_vehicle_heartbeats`' choice
    counts and none is refused."""
    none = np.zeros((0, 9), dtype=np.int64)
    if c.believed is None or not c.heartbeats:
        return (*_vehicle_heartbeats(c.heartbeats), none)
    arr = np.array(c.heartbeats, dtype=np.int64)
    ok = np.fromiter(((int(r[0]), int(r[8])) in c.believed for r in arr), dtype=bool, count=len(arr))
    if not ok.any():
        vehicle, autopilot, _ = _vehicle_heartbeats(c.heartbeats)
        return vehicle, autopilot, none, none
    best = _busiest_source(arr[ok])
    ids = arr[:, 1] * 256 + arr[:, 2]
    order = np.argsort(arr[:, 0], kind="stable")
    arr, ok, ids = arr[order], ok[order], ids[order]
    mine = ids == best
    believed, refused = arr[mine & ok], arr[mine & ~ok]
    return (best // 256, best % 256), int(np.bincount(believed[:, 4]).argmax()), believed, refused


def _timeline(hb: np.ndarray, autopilot: int | None, origin: int, end_host_s: float | None,
              series: RunSeries) -> tuple[ModeSegment, ...]:
    """:func:`mode_timeline` of heartbeat rows, on vehicle time too when the log has steps."""
    if not len(hb):
        return ()
    modes = mode_timeline((hb[:, 0] - origin) * 1e-9, autopilot or 0, hb[:, 5], hb[:, 6], hb[:, 7],
                          end_host_s=end_host_s)
    if len(series):
        ends = series.vehicle_time_of([x for m in modes for x in (m.start_host_s, m.end_host_s)])
        modes = tuple(dataclasses.replace(m, start_time_s=float(ends[2 * i]),
                                          end_time_s=float(ends[2 * i + 1]))
                      for i, m in enumerate(modes))
    return modes


def _series(c: _Collector, origin_ns: int) -> RunSeries:
    if c.step_parts:
        cols = {name: np.concatenate(col) for name, col in zip(_STEP_COLUMNS, zip(*c.step_parts))}
    else:
        cols = {name: np.zeros((0, 3) if name in _STEP_VECTORS else 0,
                               dtype=np.int64 if name in ("step", "limits", "state_received_ns",
                                                          "setpoint_sent_ns") else float)
                for name in _STEP_COLUMNS}
        cols["phase"] = np.zeros(0, dtype=str)
    order = np.argsort(cols["step"], kind="stable")
    cols = {name: v[order] for name, v in cols.items()}
    tx_ns, rx_ns = cols["setpoint_sent_ns"], cols["state_received_ns"]
    return RunSeries(
        host_s=(tx_ns - origin_ns).astype(float) * 1e-9,
        state_host_s=(rx_ns - origin_ns).astype(float) * 1e-9,
        latency_ms=(tx_ns - rx_ns).astype(float) * 1e-6,
        **cols,
    )


def analyze(
    path: str | os.PathLike[str],
    *,
    settle_s: float = DEFAULT_SETTLE_S,
    progress: Callable[[float, int], None] | None = None,
) -> RunAnalysis:
    """Analyse one recorded run.

    Args:
        path: MCAP log written by :class:`ucfas_mav.log.recorder.Recorder`.
        settle_s: vehicle time after the first tracking step excluded from the tracking
            error statistics [s].
        progress: called now and then during the scan with (fraction of the file read,
            messages so far).

    Raises:
        LogError: missing, empty, non-MCAP or unreadable file.
    """
    t_start = time.perf_counter()
    p = Path(path)
    if not p.exists():
        raise LogError(f"{p}: no such file")
    if not p.is_file():
        raise LogError(f"{p}: not a file")
    if not (math.isfinite(settle_s) and settle_s >= 0):
        raise ValueError(f"settle_s must be finite and >= 0, got {settle_s}")
    collector = _Collector()
    scan = scan_topics(p, _wanted, collector, wants_times=_wants_times, progress=progress)
    if scan.messages == 0:
        if scan.corrupt_chunks:
            raise LogError(f"{p}: corrupt MCAP ({scan.corrupt_chunks} unreadable chunks, no messages)")
        if scan.truncated:
            raise LogError(f"{p}: truncated MCAP with no complete message")
        raise LogError(f"{p}: the log holds no messages")
    metadata = scan.metadata.get("run", {})
    clock = log_time_clock(scan.metadata)
    origin = scan.start_ns or 0  # the first message's log time: the host's, on either clock
    duration = ((scan.end_ns or 0) - origin) * 1e-9
    series = _series(collector, origin)
    if clock == "vehicle":  # log times run on the vehicle's clock: the host's end from publish times
        host_ends = [int(series.setpoint_sent_ns.max()) if len(series) else origin]
        host_ends += [max(r[0] for r in collector.heartbeats)] if collector.heartbeats else []
        host_ends += [max(t for t, _ in rows) for rows in collector.messages.values() if rows]
        duration = (max(host_ends) - origin) * 1e-9

    tracking = None
    thrust_max = torque_max = float("nan")
    finite = (
        np.isfinite(series.time_s)
        & np.isfinite(series.position_ned_m).all(axis=1)
        & np.isfinite(series.reference_ned_m).all(axis=1)
        & np.isfinite(series.euler_rad[:, 2])
        & np.isfinite(series.reference_yaw_rad)
        & np.isfinite(series.thrust_n)
        & np.isfinite(series.torque_frd_nm).all(axis=1)
    )
    track = series.tracking & finite
    vehicle, autopilot, hb, refused_hb = _believed_heartbeats(collector)
    if np.count_nonzero(track) >= 2:  # as ``ucfas-mav fly``: no metrics from a single sample
        tracking = tracking_metrics(
            series.time_s[track],
            series.position_ned_m[track],
            series.reference_ned_m[track],
            series.euler_rad[track, 2],
            series.reference_yaw_rad[track],
            saturated=series.saturated[track],
            thrust_n=series.thrust_n[track],
            torque_frd_nm=series.torque_frd_nm[track],
            settle_s=settle_s,
            true_position_ned_m=_true_positions(collector, metadata, vehicle, series.time_s[track]),
        )
        t_track = series.time_s[track]
        window = t_track >= t_track[0] + tracking.settle_s
        thrust_max = float(np.abs(series.thrust_n[track][window]).max())
        torque_max = float(np.linalg.norm(series.torque_frd_nm[track][window], axis=1).max())
    sat_total = 0.0
    if len(series) > 1:
        dt = np.diff(series.time_s, append=series.time_s[-1])
        dt = np.where(np.isfinite(dt) & (dt > 0), dt, 0.0)  # a NaN or reset vehicle time adds nothing
        sat_total = float(np.sum(dt[series.saturated]))
    timing = None
    if len(series):
        flight = series.phase != FlightPhase.PREFLIGHT.value
        if not flight.any():
            flight = np.ones(len(series), dtype=bool)
        timing = loop_timing(
            series.state_received_ns[flight],
            series.setpoint_sent_ns[flight],
            compute_s=series.compute_s[flight],
            nominal_period_s=_nominal_period_s(metadata),
            vehicle_time_s=series.time_s[flight],
            lockstep=_lockstep(metadata),
        )
        armed_steps = series.phase != FlightPhase.PREFLIGHT.value
        if armed_steps.any():
            gap_s, gap_i = longest_setpoint_gap(series.setpoint_sent_ns, armed_steps)
            timing = dataclasses.replace(
                timing,
                max_setpoint_gap_armed_ms=gap_s * 1e3,
                max_setpoint_gap_phase=str(series.phase[gap_i]) if gap_i >= 0 else "",
            )
    loss = message_loss(*collector.raw_columns())
    modes = _timeline(hb, autopilot, origin, duration, series)
    refused_modes = _timeline(refused_hb, autopilot, origin, None, series)
    phases = phase_segments(series.step, series.phase, series.time_s, series.host_s)
    topics = {scan.topics.get(cid, f"<channel {cid}>"): n for cid, n in sorted(scan.counts.items())}
    return RunAnalysis(
        path=p,
        metadata=dict(metadata),
        tracking=tracking,
        tracking_phase=TRACK_PHASE,
        saturated_total_s=sat_total,
        thrust_max_n=thrust_max,
        torque_max_nm=torque_max,
        timing=timing,
        loss=loss,
        modes=modes,
        refused_modes=refused_modes,
        refused_heartbeats=len(refused_hb),
        heartbeat_verdicts=collector.believed is not None,
        vehicle=vehicle,
        autopilot=autopilot,
        phases=phases,
        steps=len(series),
        duration_s=duration,
        messages=scan.messages,
        topics=topics,
        finished=scan.finished,
        truncated=scan.truncated,
        corrupt_chunks=scan.corrupt_chunks,
        decode_errors=collector.decode_errors,
        nonfinite_steps=int(np.count_nonzero(~finite)),
        series=series,
        reports=_vehicle_reports(collector.messages),
        log_time_clock=clock,
        analysis_s=time.perf_counter() - t_start,
    )
