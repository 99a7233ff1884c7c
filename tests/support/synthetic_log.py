"""A synthetic flight log with a closed-form trajectory, for the analysis tests and benchmark."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

from ucfas_mav.core.types import (
    Command,
    ControlOutput,
    FlightPhase,
    Limit,
    ReferenceSample,
    StepRecord,
    VehicleState,
)
from ucfas_mav.log.format import Direction, RunMetadata
from ucfas_mav.log.recorder import Recorder

T0_NS = 1_765_000_000_000_000_000  # host wall time of the first step [ns since epoch]

# PX4 custom modes (main << 16 | sub << 24)
PX4_POSCTL = 3 << 16
PX4_OFFBOARD = 6 << 16
PX4_AUTO_LOITER = (4 << 16) | (3 << 24)
PX4_AUTO_LAND = (4 << 16) | (6 << 24)


ARMED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED
DISARMED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


@dataclass
class SynthSpec:
    """The scripted run. Step k has vehicle time (k + skipped states before it) / rate_hz.

    Phases in order: preflight, takeoff, track, hold, land (seconds each). In the track
    phase the flown position is the reference plus ``early_error_east_m`` east before
    ``settle_s`` and ``error_east_m`` east after, the yaw the reference plus
    ``yaw_error_rad``; elsewhere the error is ``other_error_east_m`` (must not count).
    Latency of step k is ``latency_base_us + latency_step_us * (k % 100)``. The setpoint
    interval is the nominal period, except ``missed`` (interval ``missed_interval_ms``) and
    ``near_miss`` (``near_miss_interval_ms``, under 1.5 periods). The vehicle (1, 1) skips
    ``seq_skips[k]`` sequence numbers before its ATTITUDE of step k, a second source
    ``(1, 154)`` (heartbeat only) skips ``other_seq_skips[i]`` before its i-th heartbeat.
    """

    rate_hz: float = 250.0
    preflight_s: float = 1.0
    takeoff_s: float = 2.0
    track_s: float = 14.0
    hold_s: float = 1.0
    land_s: float = 2.2
    settle_s: float = 10.0
    early_error_east_m: float = 0.5
    error_east_m: float = 0.1
    other_error_east_m: float = 3.0
    yaw_error_rad: float = 0.05
    thrust_n: float = 6.125
    torque_frd_nm: tuple[float, float, float] = (0.01, -0.02, 0.005)
    latency_base_us: int = 100
    latency_step_us: int = 10
    missed: tuple[int, ...] = (700, 1800, 3001)
    missed_interval_ms: float = 10.0
    near_miss: tuple[int, ...] = (900, 2500)
    near_miss_interval_ms: float = 5.9
    saturated_track_steps: tuple[int, int] = (100, 350)  # [first, last) offsets into the track phase
    seq_skips: dict[int, int] = field(default_factory=lambda: {10: 3, 400: 1, 2222: 7, 4000: 255})
    other_seq_skips: dict[int, int] = field(default_factory=lambda: {2: 2, 5: 1})
    foxglove_rate_hz: float = 50.0
    autopilot: str = "px4"  # or "ardupilot" (ArduCopter mode numbers in the heartbeats)
    flush_interval_s: float = 1.0  # recorder chunk flush interval (small: many chunks)
    writer: str = "auto"  # recorder writer ("thread" with flush 0: a chunk per writer batch)
    nan_steps: tuple[int, ...] = ()  # steps whose state position is NaN (a guarded step)
    lockstep: bool = False  # recorded as a lockstep run (metadata extra.lockstep)
    skipped_states: tuple[int, ...] = ()  # before these steps the vehicle time jumps one extra period
    bridge_seq_skips: dict[int, int] = field(default_factory=dict)  # before the bridge's setpoint of step k
    vehicle_side: bool = False  # the vehicle's own log (sim-vehicle --record): directions swapped, no steps

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.rate_hz)

    def phase_steps(self) -> list[tuple[FlightPhase, int]]:
        r = self.rate_hz
        return [
            (FlightPhase.PREFLIGHT, round(self.preflight_s * r)),
            (FlightPhase.TAKEOFF, round(self.takeoff_s * r)),
            (FlightPhase.TRACK, round(self.track_s * r)),
            (FlightPhase.HOLD, round(self.hold_s * r)),
            (FlightPhase.LAND, round(self.land_s * r)),
        ]

    @property
    def steps(self) -> int:
        return sum(n for _, n in self.phase_steps())

    @property
    def track_first(self) -> int:
        ph = self.phase_steps()
        return ph[0][1] + ph[1][1]

    def mode_at(self, phase: FlightPhase) -> tuple[int, int]:
        """(base_mode, custom_mode) of the vehicle's heartbeat during a phase."""
        if self.autopilot == "ardupilot":  # STABILIZE 0, GUIDED 4, LOITER 5, LAND 9
            return {
                FlightPhase.PREFLIGHT: (DISARMED, 0),
                FlightPhase.TAKEOFF: (ARMED, 4),
                FlightPhase.TRACK: (ARMED, 4),
                FlightPhase.HOLD: (ARMED, 5),
                FlightPhase.LAND: (ARMED, 9),
            }[phase]
        return {
            FlightPhase.PREFLIGHT: (DISARMED, PX4_POSCTL),
            FlightPhase.TAKEOFF: (ARMED, PX4_OFFBOARD),
            FlightPhase.TRACK: (ARMED, PX4_OFFBOARD),
            FlightPhase.HOLD: (ARMED, PX4_AUTO_LOITER),
            FlightPhase.LAND: (ARMED, PX4_AUTO_LAND),
        }[phase]

    @property
    def expected_lost(self) -> int:
        return sum(self.seq_skips.values()) + sum(self.other_seq_skips.values())


def reference_at(t_s: float) -> ReferenceSample:
    """A gentle circle at 2 m altitude with a yaw wave (analytic, NED)."""
    w = 0.5
    return ReferenceSample(
        time_s=t_s,
        position_ned_m=(math.cos(w * t_s), math.sin(w * t_s), -2.0),
        velocity_ned_mps=(-w * math.sin(w * t_s), w * math.cos(w * t_s), 0.0),
        yaw_rad=0.3 * math.sin(0.2 * t_s),
        yaw_rate_radps=0.06 * math.cos(0.2 * t_s),
    )


def write_synthetic_log(path: Path, spec: SynthSpec | None = None) -> SynthSpec:
    """Record the scripted run to ``path``; returns the spec used."""
    spec = spec or SynthSpec()
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    other = mavlink.MAVLink(None, srcSystem=1, srcComponent=154)
    bridge = mavlink.MAVLink(None, srcSystem=1, srcComponent=191)
    meta = RunMetadata(vehicle="synthetic", autopilot="px4", output_mode="thrust-torque",
                       rate_hz=spec.rate_hz,
                       extra={"lockstep": str(spec.lockstep), "period_us": str(round(1e6 / spec.rate_hz))})
    rec = Recorder(path, meta, foxglove_rate_hz=spec.foxglove_rate_hz,
                   flush_interval_s=spec.flush_interval_s, max_queue=10_000_000, writer=spec.writer)
    period = spec.period_ns
    missed = set(spec.missed)
    near = set(spec.near_miss)
    sat_a, sat_b = spec.saturated_track_steps
    other_hb = 0
    autopilot = mavlink.MAV_AUTOPILOT_PX4
    if spec.autopilot == "ardupilot":
        autopilot = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA

    def send(mav: mavlink.MAVLink, direction: Direction, msg: object, t_ns: int, skip: int = 0) -> None:
        if spec.vehicle_side:  # the vehicle's own recording: what it sends is tx, what it receives rx
            direction = Direction.TX if direction is Direction.RX else Direction.RX
        mav.seq = (mav.seq + skip) % 256
        raw = msg.pack(mav)  # type: ignore[attr-defined]
        mav.seq = (mav.seq + 1) % 256
        rec.frame(direction, raw, t_ns, msg)

    sent_ns = T0_NS
    k = 0
    skipped = 0
    track_t0: float | None = None
    track_first = spec.track_first
    try:
        for phase, count in spec.phase_steps():
            for _ in range(count):
                if k > 0:
                    if k in missed:
                        sent_ns += round(spec.missed_interval_ms * 1e6)
                    elif k in near:
                        sent_ns += round(spec.near_miss_interval_ms * 1e6)
                    else:
                        sent_ns += period
                if k in spec.skipped_states:
                    skipped += 1
                t_s = (k + skipped) / spec.rate_hz
                latency_ns = (spec.latency_base_us + spec.latency_step_us * (k % 100)) * 1000
                rx_ns = sent_ns - latency_ns
                ref = reference_at(t_s)
                if phase is FlightPhase.TRACK:
                    if track_t0 is None:
                        track_t0 = t_s
                    early = t_s < track_t0 + spec.settle_s
                    east = spec.early_error_east_m if early else spec.error_east_m
                    yaw = ref.yaw_rad + spec.yaw_error_rad
                    j = k - track_first
                    limits = Limit.TORQUE_X if sat_a <= j < sat_b else Limit.NONE
                else:
                    east = spec.other_error_east_m
                    yaw = ref.yaw_rad + 1.0
                    limits = Limit.THRUST_HIGH
                p = ref.position_ned_m
                pos = (math.nan if k in spec.nan_steps else p[0], p[1] + east, p[2])
                euler = (0.01, -0.02, yaw)
                if k % round(spec.rate_hz) == 0:  # 1 Hz heartbeats: vehicle, second component, ours
                    base, custom = spec.mode_at(phase)
                    send(vehicle, Direction.RX, mavlink.MAVLink_heartbeat_message(
                        mavlink.MAV_TYPE_QUADROTOR, autopilot, base, custom,
                        mavlink.MAV_STATE_ACTIVE, 3), rx_ns - 3000)
                    send(other, Direction.RX, mavlink.MAVLink_heartbeat_message(
                        mavlink.MAV_TYPE_CAMERA, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
                        rx_ns - 2000, spec.other_seq_skips.get(other_hb, 0))
                    other_hb += 1
                    send(bridge, Direction.TX, mavlink.MAVLink_heartbeat_message(
                        mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3),
                        rx_ns - 1000)
                ms = round(t_s * 1000)
                att = mavlink.MAVLink_attitude_message(ms, *euler, 0.0, 0.0, 0.0)
                send(vehicle, Direction.RX, att, rx_ns - 500, spec.seq_skips.get(k, 0))
                lpn = mavlink.MAVLink_local_position_ned_message(ms, *pos, 0.0, 0.0, 0.0)
                send(vehicle, Direction.RX, lpn, rx_ns)
                state = VehicleState(t_s, pos, ref.velocity_ned_mps, euler, (0.0, 0.0, 0.0))
                cmd = Command(spec.thrust_n, spec.torque_frd_nm)
                if not spec.vehicle_side:
                    rec.step(StepRecord(k, phase, state, ref, ControlOutput(cmd, limits), rx_ns, sent_ns,
                                        compute_s=latency_ns * 0.5e-9, state_age_s=latency_ns * 1e-9))
                thr = spec.thrust_n / 15.0
                send(bridge, Direction.TX, mavlink.MAVLink_set_actuator_control_target_message(
                    round(t_s * 1e6), 0, 1, 1, [0.1, -0.2, 0.05, thr, 0, 0, 0, 0]), sent_ns,
                    spec.bridge_seq_skips.get(k, 0))
                k += 1
    finally:
        summary = rec.close()
    assert summary.finished and not summary.dropped, summary.describe()
    _check_step_count(path, 0 if spec.vehicle_side else spec.steps)
    return spec


def _check_step_count(path: Path, steps: int) -> None:
    """The file's own statistics hold every step (a recorder that loses data fails here)."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None, f"{path}: no summary section"
    counts = summary.statistics.channel_message_counts
    written = sum(n for cid, n in counts.items() if summary.channels[cid].topic == "/ucfas/step")
    if steps == 0 and not written:
        return
    assert written == steps, f"the recorder wrote {written} of {steps} steps"
