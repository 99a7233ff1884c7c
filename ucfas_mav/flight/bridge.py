"""The offboard control loop: vehicle state in, controller, setpoint out, every step recorded.

:class:`Bridge` drives one flight on an open link whose handshake up to streaming is done
(:class:`~ucfas_mav.mavlink.autopilot.VehicleSetup`):

1. **Preflight**: answers every state with an idle setpoint (zero thrust, zero torque /
   rates) for ``preflight_s`` of vehicle time, then asks for the control mode (PX4
   OFFBOARD needs the stream first; ArduPilot GUIDED / GUIDED_NOGPS) and arms, every
   COMMAND_ACK checked, while the stream goes on.
2. **Flight**: builds a :class:`~ucfas_mav.core.types.VehicleState` from ATTITUDE and
   LOCAL_POSITION_NED (in lockstep the pair with the same ``time_boot_ms``, the state
   time then being the exact multiple of the control period; in real time the newest
   ATTITUDE with the newest LOCAL_POSITION_NED, waiting up to a third of a period for the
   matching one when the vehicle sends them in pairs), samples the
   :class:`~ucfas_mav.reference.plan.FlightPlan` at the state's time, runs the controller and sends
   the setpoint. A :class:`~ucfas_mav.core.types.StepRecord` per step goes to the recorder:
   state age, compute time, state-received-to-setpoint-sent latency. On the bundled vehicle
   the ground-truth ODOMETRY stream is kept beside (never given to the controller) and the
   end-of-flight metrics carry the true error too (``true_position_rms_m``).
3. **End**: after touchdown, idle setpoints and DISARM.

Faults:

* Lockstep: no state group ``repoll_s`` after a setpoint -> REQUEST_MESSAGE(ATTITUDE)
  (re-sends the current state without advancing time), again every ``repoll_s`` while
  none comes, and the last setpoint is sent again if the vehicle is still at the state
  it answered.
* State older than ``stale_s`` -> hold-level fallback setpoints (phase FALLBACK,
  dead-reckoned levelling, :class:`~ucfas_mav.mavlink.setpoints.HoldLevel`) at the control rate;
  state back within ``stale_abort_s`` -> rejoin the plan through a recovery transition;
  else :class:`FlightAbortError` (clear message, exit code 3).
* The vehicle leaves the control mode: from the offboard-loss failsafe hold (PX4
  AUTO.LOITER) the bridge re-engages (up to ``reengage_limit`` times, rejoining through
  a recovery transition); any other mode change is the pilot's decision: the bridge stops
  streaming and ends with :class:`FlightAbortError`. Disarmed in flight: FlightAbortError.
* ``watchdog()`` (the bundled vehicle's process) reporting an exit: FlightAbortError at once.
* Ctrl-C (KeyboardInterrupt): with the bundled vehicle, command LAND and wait for it to
  land and disarm (a second Ctrl-C stops waiting); with PX4 / ArduPilot stop streaming
  and leave the vehicle to its offboard-loss failsafe (PX4: COM_OBL_RC_ACT after
  COM_OF_LOSS_T; ArduPilot: level and hold after GUID_TIMEOUT). Exit code 130.

Progress and faults go to this module's logger (``logging``, the package logger
:mod:`ucfas_mav.core.logs`); no log call is made on the per-step path but for warnings, whose
text is formatted only when a handler takes them.
"""

from __future__ import annotations

import gc
import logging
import math
import sys
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from threadpoolctl import threadpool_limits

from ucfas_mav.core import clock
from ucfas_mav.core.errors import UcfasError
from ucfas_mav.core.metrics import (
    DEFAULT_SETTLE_S,
    LongestSetpointGap,
    StreamingDistribution,
    StreamingTrackingMetrics,
    TrackingMetrics,
    setpoint_gap_periods,
)
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.rt import set_fifo_priority
from ucfas_mav.core.types import (
    SATURATION_MASK,
    ZERO3,
    Controller,
    ControlOutput,
    FlightPhase,
    Limit,
    ReferenceSample,
    StepRecord,
    Vec3,
    VehicleState,
)
from ucfas_mav.flight.plausibility import (
    PlausibilityLimits,
    TelemetryFilter,
)
from ucfas_mav.flight.supervision import FlightEnvelope, FlightSupervisor, on_ground
from ucfas_mav.mavlink.autopilot import (
    Autopilot,
    CommandRequest,
    Flavor,
    HandshakeError,
    HeartbeatRequest,
    VehicleSetup,
    VehicleStatus,
)
from ucfas_mav.mavlink.link import MavLink, mavlink
from ucfas_mav.mavlink.setpoints import IDLE_COMMAND, HoldLevel, SetpointEncoder
from ucfas_mav.reference.plan import FlightPlan, PlanOptions, recovery_transition, retimed
from ucfas_mav.reference.trajectories import Trajectory, Transition

_LOG = logging.getLogger(__name__)

EXIT_OK = 0
EXIT_HANDSHAKE = 1
EXIT_ABORTED = 3
EXIT_INTERRUPTED = 130

_ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
_LOCAL_NED = mavlink.MAV_FRAME_LOCAL_NED
#: Interval between the bridge's TIMESYNC requests [s].
TIMESYNC_INTERVAL_S = 1.0
_IDLE = ControlOutput(IDLE_COMMAND)
_PX4_AUTO_LOITER = (4 << 16) | (3 << 24)


#: Tracking samples per second of the track below which (half of it) a flight that reached
#: its plan's end did not track [Hz].
MIN_TRACK_SAMPLE_RATE_HZ = 20.0


class ReentrancyError(UcfasError, RuntimeError):
    """The control loop was entered from inside a blocking autopilot wait (a programming error)."""


class FlightAbortError(UcfasError, RuntimeError):
    """The flight stopped before the plan's end (message says why); ``exit_code`` for the CLI."""

    def __init__(self, message: str, exit_code: int = EXIT_ABORTED) -> None:
        super().__init__(message)
        self.exit_code = exit_code


class EnvelopeError(FlightAbortError):
    """The flight left its envelope: the bridge takes the safe action, then ends (exit 3)."""


@dataclass(frozen=True, slots=True)
class BridgeConfig:
    """Timing and fault-handling knobs of the loop.

    Attributes:
        rate_hz: control rate [Hz] (the ATTITUDE / LOCAL_POSITION_NED interval).
        preflight_s: vehicle time streaming idle setpoints before the mode request [s].
        repoll_s: lockstep: wall time without a state before REQUEST_MESSAGE, and between
            repeated ones while it stays away [s].
        stale_s: state age that starts the hold-level fallback [s] (None: 0.1 s in real
            time; 2.5 s in lockstep, past the vehicle's 2 s lockstep timeout: a lockstep
            vehicle does not move without a setpoint, so a late state is a slow vehicle
            process or a lost datagram (re-polled), and a fallback setpoint, which would
            advance it, must not depend on the machine's load).
        stale_abort_s: fallback time after which the flight is abandoned [s].
        recovery_s: length of the transition that rejoins the plan [s].
        reengage_limit: re-entries into the control mode after a failsafe hold.
        guided_nogps: ArduPilot: GUIDED_NOGPS instead of GUIDED.
        land_wait_s: after Ctrl-C with the bundled vehicle, wait this long for it to land [s].
        plan: flight-plan options.
        settle_s: settling time excluded from the tracking metrics [s].
        envelope: tilt, altitude and tracking-error limits that end the flight
            (:class:`~ucfas_mav.flight.supervision.FlightEnvelope`).
        safe_hold_s: after an envelope violation, the bundled vehicle gets hold-level
            setpoints this long before LAND is commanded [s].
        realtime_priority: real time only: SCHED_FIFO priority (1-99) of the loop thread
            while it flies, so other processes cannot delay an answer by a scheduler slice
            (default 5: below the bundled vehicle's 10); 0 = normal scheduling. Where the OS
            refuses (not root, no CAP_SYS_NICE / RLIMIT_RTPRIO) the loop runs normally.
    """

    rate_hz: float = 250.0
    preflight_s: float = 1.2
    repoll_s: float = 0.1
    stale_s: float | None = None
    stale_abort_s: float = 1.0
    recovery_s: float = 3.0
    reengage_limit: int = 3
    guided_nogps: bool = False
    land_wait_s: float = 30.0
    plan: PlanOptions = field(default_factory=PlanOptions)
    settle_s: float = DEFAULT_SETTLE_S
    envelope: FlightEnvelope = field(default_factory=FlightEnvelope)
    safe_hold_s: float = 0.5
    realtime_priority: int = 5

    def __post_init__(self) -> None:
        if not 0 <= self.realtime_priority <= 99:
            raise ValueError(f"real-time priority must be in [0, 99], got {self.realtime_priority}")
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 2000.0):
            raise ValueError(f"control rate must be in [1, 2000] Hz, got {self.rate_hz}")

    @property
    def period_us(self) -> int:
        """Control period [us], integer as SET_MESSAGE_INTERVAL carries it."""
        return round(1e6 / self.rate_hz)


@dataclass
class FlightResult:
    """What the flight did.

    Attributes:
        exit_code: 0 completed, 3 aborted, 130 interrupted.
        message: one line for the user.
        steps: control steps sent (all phases).
        metrics: tracking metrics over the TRACK phase (None if it never started).
        latency_s, compute_s: distributions of the per-step state-received-to-setpoint-sent
            latency and of the controller compute time [s] (flight phases, not preflight;
            1 us bins, exact maximum).
        missed_periods: the bridge's own misses: states that waited over half a period
            unanswered until a newer one arrived.
        superseded_states: states that arrived in one burst with a newer one (the vehicle
            batched periods); only the newest is answered.
        setpoint_gaps: control periods without a setpoint, whatever the cause
            (:func:`ucfas_mav.core.metrics.setpoint_gap_periods` over the intervals between
            consecutive flight setpoints, on the host clock in real time and the vehicle clock
            in lockstep; the number ``ucfas-mav analyze`` computes from the log).
        max_setpoint_gap_s: :func:`ucfas_mav.core.metrics.longest_setpoint_gap`, on
            the host clock [s] (PX4 fails over after COM_OF_LOSS_T, 1 s by default);
            ``max_setpoint_gap_phase`` the phase of the setpoint that ended it.
        link_rtt_s: link round trips measured with TIMESYNC once a second [s] (10 us bins):
            host to vehicle and back, network and both stacks, beside ``latency_s`` which is
            the bridge's own state-to-setpoint time.
        state_gaps: periods missing between consecutive states from the vehicle (its clock).
        fallback_steps: steps flown in the hold-level fallback.
        reengagements: re-entries into the control mode after a failsafe.
        flight_time_s: vehicle time from arming to the end [s].
        loop_wall_s: wall time from the first streamed setpoint to the end [s].
        counters: link and setpoint counters (frames, bad frames, clamped, non-finite).
        abort_reason: why the flight was ended before its plan did (supervision's envelope,
            a lost vehicle, a refused command...); "" when it completed or was interrupted.
    """

    exit_code: int
    message: str
    steps: int
    metrics: TrackingMetrics | None
    latency_s: StreamingDistribution
    compute_s: StreamingDistribution
    missed_periods: int
    state_gaps: int
    fallback_steps: int
    reengagements: int
    flight_time_s: float
    loop_wall_s: float = 0.0
    superseded_states: int = 0
    setpoint_gaps: int = 0
    max_setpoint_gap_s: float = 0.0
    max_setpoint_gap_phase: str = ""
    link_rtt_s: StreamingDistribution = field(default_factory=lambda: StreamingDistribution(1e-5, 1))
    counters: dict[str, int] = field(default_factory=dict)
    abort_reason: str = ""

    def latency_percentile_ms(self, q: float) -> float:
        """Percentile ``q`` (0-100) of the latency [ms] (nan without steps)."""
        return self.latency_s.percentile(q) * 1e3

    def compute_percentile_ms(self, q: float) -> float:
        """Percentile ``q`` (0-100) of the controller compute time [ms] (nan without steps)."""
        return self.compute_s.percentile(q) * 1e3


def _timing_distribution() -> StreamingDistribution:
    """1 us bins up to 0.2 s (beyond: counted, maximum exact)."""
    return StreamingDistribution(1e-6, 200_000)


class _TruthPairing:
    """Puts the ground truth (bundled vehicle's ODOMETRY) at the TRACK steps' times, in bounded
    memory: a step waits (at most :data:`_TRUTH_PENDING` of them) until a truth sample at or
    after its time has arrived; the true position is then the truth at that time, or the
    linear interpolation between the two around it when both lie within
    :data:`_TRUTH_MAX_GAP_S` (in lockstep the truth has the state's own time: exact)."""

    __slots__ = ("pending", "recent")

    def __init__(self) -> None:
        self.recent: deque[tuple[float, Vec3]] = deque(maxlen=64)
        self.pending: deque[tuple[float, Vec3]] = deque(maxlen=_TRUTH_PENDING)

    def truth(self, time_s: float, position_ned_m: Vec3) -> None:
        self.recent.append((time_s, position_ned_m))

    def resolve(self, track: StreamingTrackingMetrics) -> None:
        recent, pending = self.recent, self.pending
        if not recent:
            return
        newest = recent[-1][0]
        while pending and pending[0][0] <= newest:
            t, ref = pending.popleft()
            pos = self._at(t)
            if pos is not None:
                track.add_true(t, pos, ref)

    def _at(self, t: float) -> Vec3 | None:
        before: tuple[float, Vec3] | None = None
        after = self.recent[-1]
        for sample in reversed(self.recent):
            if sample[0] <= t:
                before = sample
                break
            after = sample
        if before is None:
            return None
        t0, p0 = before
        if t0 == t:
            return p0
        t1, p1 = after
        if t - t0 > _TRUTH_MAX_GAP_S or t1 - t > _TRUTH_MAX_GAP_S:
            return None
        w = (t - t0) / (t1 - t0)
        return (p0[0] + w * (p1[0] - p0[0]), p0[1] + w * (p1[1] - p0[1]), p0[2] + w * (p1[2] - p0[2]))


#: TRACK steps that may wait for their ground truth, and the widest truth gap bridged [s].
_TRUTH_PENDING = 256
_TRUTH_MAX_GAP_S = 0.05


class _PlanProgress:
    """The plan flown and where the flight is in it.

    Attributes:
        plan: the flight plan, made at the first armed step (None before).
        t_arm_s: the vehicle time of that step [s] (plan time 0; None before).
        armed_at_start: the vehicle was armed before the bridge armed it (in the air: the
            ground is the local origin's altitude, not the takeoff point).
        override: a recovery transition rejoining the plan: (start, end) in plan time [s] and
            the transition; None when the plan itself is flown.
        done: the plan's end was reached on the ground.
        end_wait_s: the vehicle time [s] at which the plan ended with the vehicle not yet on
            the ground (None: not waiting).
        supervisor: the flight envelope's checks, from the first armed step.
    """

    __slots__ = ("armed_at_start", "done", "end_wait_s", "override", "plan", "supervisor", "t_arm_s")

    def __init__(self) -> None:
        self.plan: FlightPlan | None = None
        self.t_arm_s: float | None = None
        self.armed_at_start = False
        self.override: tuple[float, float, Transition] | None = None
        self.done = False
        self.end_wait_s: float | None = None
        self.supervisor: FlightSupervisor | None = None


class _Telemetry:
    """The state group being assembled from ATTITUDE and LOCAL_POSITION_NED.

    Attributes:
        att, lpn: the newest ATTITUDE and LOCAL_POSITION_NED of the vehicle (codec records), or None.
        att_ns, lpn_ns: their receive times on the host clock [ns].
        paired: the vehicle sends the two with the same ``time_boot_ms`` (always so in lockstep;
            in real time once one matching pair was seen), so an ATTITUDE waits for its partner.
        last_stepped_ms: ``time_boot_ms`` of the ATTITUDE last answered [ms] (-1: none, or
            answer the next one even if it repeats).
        prev_att_ms: the newest ATTITUDE ``time_boot_ms`` seen [ms] (-1: none), for the state gaps.
    """

    __slots__ = ("att", "att_ns", "last_stepped_ms", "lpn", "lpn_ns", "paired", "prev_att_ms")

    def __init__(self, lockstep: bool) -> None:
        self.att: Any = None
        self.lpn: Any = None
        self.att_ns = 0
        self.lpn_ns = 0
        self.paired = lockstep
        self.last_stepped_ms = -1
        self.prev_att_ms = -1


class _LastExchange:
    """The last state accepted and the last setpoint sent.

    Attributes:
        state: the last state that passed the checks (None before the first).
        state_mono: when it was taken in, on ``time.monotonic()`` [s] (the bridge's start
            before any): its age starts the fallback.
        send_mono: when a setpoint or a re-poll last went out, on ``time.monotonic()`` [s].
        setpoint: the last setpoint sent (None before the first).
        sent_since_accept: setpoints sent since a state was last accepted (the plausibility
            check widens its bounds by them).
        next_reject_log: ``time.monotonic()`` [s] before which a rejected state is not logged.
    """

    __slots__ = ("next_reject_log", "send_mono", "sent_since_accept", "setpoint", "state", "state_mono")

    def __init__(self) -> None:
        self.state: VehicleState | None = None
        self.state_mono = time.monotonic()
        self.send_mono = time.monotonic()
        self.setpoint: Any = None
        self.sent_since_accept = 0
        self.next_reject_log = 0.0


class _Fallback:
    """The hold-level fallback while the state is stale.

    Attributes:
        hold: the dead-reckoned levelling under way, or None when the state is fresh.
        started_mono: when it began, on ``time.monotonic()`` [s].
        next_send_mono: when its next setpoint is due, on ``time.monotonic()`` [s] (one period apart).
    """

    __slots__ = ("hold", "next_send_mono", "started_mono")

    def __init__(self) -> None:
        self.hold: HoldLevel | None = None
        self.started_mono = 0.0
        self.next_send_mono = 0.0


class _ModeWatch:
    """The vehicle's arming and control mode as its believed heartbeats show them in flight.

    Attributes:
        ok_after: ``time.monotonic()`` [s] before which a heartbeat's mode is not judged (the
            mode request settling; inf before arming and while re-engaging).
        lost: the name of the mode the vehicle left the control mode for, until handled.
        lost_custom: that heartbeat's ``custom_mode``.
        disarmed_in_flight: a heartbeat showed the vehicle disarmed while flying.
        reengage: the control-mode request after a failsafe hold, while under way.
    """

    __slots__ = ("disarmed_in_flight", "lost", "lost_custom", "ok_after", "reengage")

    def __init__(self) -> None:
        self.ok_after = math.inf
        self.lost: str | None = None
        self.lost_custom = 0
        self.disarmed_in_flight = False
        self.reengage: CommandRequest | None = None


class _FlightStats:
    """The flight's counts and distributions, for :class:`FlightResult`.

    Attributes:
        steps: setpoints sent (all phases); flight_steps: those sent while flying.
        latency, compute: state-received-to-setpoint-sent and controller times [s] (flight steps).
        track: the tracking metrics over the TRACK phase.
        missed_periods, superseded_states, state_gaps, fallback_steps, reengagements: as in
            :class:`FlightResult`.
        wall_start, wall_end: the loop's start and end on ``time.monotonic()`` [s] (end: None
            while it runs).
    """

    __slots__ = (
        "compute", "fallback_steps", "flight_steps", "latency", "missed_periods", "reengagements",
        "state_gaps", "steps", "superseded_states", "track", "wall_end", "wall_start",
    )

    def __init__(self, settle_s: float) -> None:
        self.steps = 0
        self.flight_steps = 0
        self.latency = _timing_distribution()
        self.compute = _timing_distribution()
        self.track = StreamingTrackingMetrics(settle_s)
        self.missed_periods = 0
        self.superseded_states = 0
        self.state_gaps = 0
        self.fallback_steps = 0
        self.reengagements = 0
        self.wall_start = time.monotonic()
        self.wall_end: float | None = None


class _SetpointIntervals:
    """The intervals between setpoints (:meth:`Bridge._note_sent`).

    Attributes:
        gap: the longest interval while armed, on the host clock (its ``gap_s`` [s]).
        max_gap_s: that interval [s]; max_gap_phase: the phase of the setpoint that ended it.
        setpoint_gaps: control periods without a setpoint between consecutive flight setpoints.
        prev_sent_ns: the previous setpoint's send time on the host clock [ns] (0: none).
        prev_step_time_s: the vehicle time of the state it answered [s] (None: a fallback setpoint).
        prev_sent_flying: it was sent while flying.
    """

    __slots__ = ("gap", "max_gap_phase", "max_gap_s", "prev_sent_flying", "prev_sent_ns", "prev_step_time_s",
                 "setpoint_gaps")

    def __init__(self) -> None:
        self.gap = LongestSetpointGap()
        self.max_gap_s = 0.0
        self.max_gap_phase = ""
        self.setpoint_gaps = 0
        self.prev_sent_ns = 0
        self.prev_step_time_s: float | None = None
        self.prev_sent_flying = False


class _TimeSync:
    """The link round trip measured with TIMESYNC (:meth:`Bridge._send_timesync`).

    Attributes:
        next_mono: when the next request is due, on ``time.monotonic()`` [s].
        pending: the ``ts1`` [ns, host clock] of requests not answered yet (at most 16, oldest first).
        rtt_s: the round trips [s] (10 us bins up to 2 s).
    """

    __slots__ = ("next_mono", "pending", "rtt_s")

    def __init__(self) -> None:
        self.next_mono = 0.0
        self.pending: dict[int, None] = {}
        self.rtt_s = StreamingDistribution(1e-5, 200_000)

    def request(self, now_mono: float, ts1_ns: int) -> None:
        """A request with ``ts1`` = ``ts1_ns`` goes out now; the next one is due an interval later."""
        self.next_mono = now_mono + TIMESYNC_INTERVAL_S
        if len(self.pending) >= 16:  # unanswered: forget the oldest
            del self.pending[next(iter(self.pending))]
        self.pending[ts1_ns] = None

    def answer(self, ts1_ns: int, rx_ns: int) -> None:
        """An answer echoing ``ts1_ns``, received at ``rx_ns`` (host clock): a round trip if
        it answers a pending request (each counted once)."""
        if ts1_ns in self.pending:
            del self.pending[ts1_ns]
            self.rtt_s.add((rx_ns - ts1_ns) * 1e-9)




class Bridge:
    """One flight of ``reference`` by ``controller`` over ``autopilot``'s link.

    Args:
        autopilot: identified vehicle, streams set, parameters read.
        setup: what the handshake learnt (identity, lockstep, period).
        controller: any :class:`~ucfas_mav.core.types.Controller` (UC-FAS by default in ``fly``).
        params: the vehicle parameters the controller uses (mass, inertia, limits).
        encoder: thrust-torque or rates-thrust setpoint encoder.
        reference: the trajectory to fly (plan: takeoff, this, hold, land).
        config: loop knobs.
        record_step: called with every :class:`StepRecord` (the recorder's ``step``).
        watchdog: returns a reason string when the vehicle is known dead (its process exited).
        progress: called about 4 times a second with (phase, plan time [s], plan length [s],
            position error [m]) for a progress display.
    """

    def __init__(
        self,
        autopilot: Autopilot,
        setup: VehicleSetup,
        controller: Controller,
        params: VehicleParams,
        encoder: SetpointEncoder,
        reference: Trajectory,
        config: BridgeConfig | None = None,
        *,
        record_step: Callable[[StepRecord], None] | None = None,
        watchdog: Callable[[], str | None] | None = None,
        progress: Callable[[FlightPhase, float, float, float], None] | None = None,
    ) -> None:
        self.ap = autopilot
        self.link: MavLink = autopilot.link
        self.setup = setup
        self.controller = controller
        self.params = params
        self.encoder = encoder
        self.reference = reference
        self.config = config or BridgeConfig()
        self._record = record_step
        self._watchdog = watchdog
        self._progress = progress
        self._next_progress = 0.0
        self.lockstep = setup.lockstep
        self.period_us = setup.period_us
        self.period_s = setup.period_us * 1e-6
        self._half_period_ns = setup.period_us * 500
        cfg = self.config
        self.stale_s = cfg.stale_s if cfg.stale_s is not None else (2.5 if self.lockstep else 0.1)
        self._ts = autopilot.target_system
        self._tc = autopilot.target_component
        self._tel = _Telemetry(self.lockstep)  # the state group being assembled
        self._last = _LastExchange()  # the last state accepted, the last setpoint sent
        self._fb = _Fallback()  # hold-level while the state is stale
        self._mode = _ModeWatch()  # arming and control mode in flight, the re-engagement
        self._stats = _FlightStats(self.config.settle_s)  # counts and distributions for the result
        self._sent = _SetpointIntervals()  # the intervals between setpoints
        self._timesync = _TimeSync()  # the link round trip
        # flight state
        self.phase = FlightPhase.PREFLIGHT
        self.flying = False
        self._prog = _PlanProgress()  # the plan flown: its start, the recovery under way, its end
        self._aborting = False
        #: the command to the autopilot under way, advanced by the receive loop (:meth:`_loop`)
        self._pending: CommandRequest | HeartbeatRequest | None = None
        # telemetry plausibility and flight supervision
        self._filter = TelemetryFilter(
            PlausibilityLimits.for_vehicle(params), lockstep=self.lockstep, period_s=self.period_s
        )
        # Ground truth (ODOMETRY from the bundled vehicle only): for the metrics, never shown
        # to the controller.
        self._truth: _TruthPairing | None = _TruthPairing() if setup.identity.bundled else None
        # The vehicle's armed state and mode as the autopilot's heartbeat gate believes them
        # (not the last heartbeat that arrived: on an unsigned link that can be anyone's).
        self.ap.on_heartbeat = self._on_heartbeat

    @property
    def plan(self) -> FlightPlan | None:
        """The flight plan, made at the first armed step (None before)."""
        return self._prog.plan

    # -- the flight's counts so far (read-only; the result carries them at the end) --------

    @property
    def steps(self) -> int:
        """Setpoints sent so far (all phases)."""
        return self._stats.steps

    @property
    def missed_periods(self) -> int:
        """States that waited over half a period unanswered until a newer one came."""
        return self._stats.missed_periods

    @property
    def superseded_states(self) -> int:
        """States that arrived in one burst with a newer one."""
        return self._stats.superseded_states

    @property
    def state_gaps(self) -> int:
        """Periods missing between consecutive states from the vehicle."""
        return self._stats.state_gaps

    @property
    def fallback_steps(self) -> int:
        """Hold-level fallback setpoints sent."""
        return self._stats.fallback_steps

    @property
    def reengagements(self) -> int:
        """Re-entries into the control mode after a failsafe."""
        return self._stats.reengagements

    @property
    def setpoint_gaps(self) -> int:
        """Control periods without a setpoint between consecutive flight setpoints."""
        return self._sent.setpoint_gaps

    @property
    def max_setpoint_gap_s(self) -> float:
        """The longest interval between setpoints while armed, on the host clock [s]."""
        return self._sent.max_gap_s

    @property
    def max_setpoint_gap_phase(self) -> str:
        """The phase of the setpoint that ended :attr:`max_setpoint_gap_s`."""
        return self._sent.max_gap_phase

    # -- telemetry ---------------------------------------------------------------------

    def _state_time_s(self, time_boot_ms: int) -> float:
        if self.lockstep:
            k = round(time_boot_ms * 1000 / self.period_us)
            if abs(k * self.period_us - time_boot_ms * 1000) < 1000:
                return k * self.period_us * 1e-6
        return time_boot_ms * 1e-3

    def _ingest(self, msgs: list[Any]) -> None:
        ts, tc = self._ts, self._tc
        tel, stats = self._tel, self._stats
        for m in msgs:
            mtype = m.msgname
            if mtype == "ATTITUDE":
                if m.sysid != ts or m.compid != tc:
                    continue
                prev = tel.att
                if (
                    prev is not None
                    and self.flying
                    and prev.time_boot_ms != tel.last_stepped_ms
                    and m.time_boot_ms != prev.time_boot_ms
                ):
                    if m.rx_ns - tel.att_ns > self._half_period_ns:
                        # waited over half a period unanswered until a newer one came
                        stats.missed_periods += 1
                    else:  # in one burst with a newer one: the vehicle's batching
                        stats.superseded_states += 1
                t_ms = m.time_boot_ms
                if self.flying and tel.prev_att_ms >= 0 and t_ms > tel.prev_att_ms:
                    gap = round((t_ms - tel.prev_att_ms) * 1000 / self.period_us) - 1
                    if gap > 0:
                        stats.state_gaps += gap
                if t_ms > tel.prev_att_ms:
                    tel.prev_att_ms = t_ms
                tel.att = m
                tel.att_ns = m.rx_ns
            elif mtype == "TIMESYNC":
                if m.tc1 != 0 and m.sysid == ts:
                    self._timesync.answer(m.ts1, m.rx_ns)
            elif mtype == "LOCAL_POSITION_NED":
                if m.sysid != ts or m.compid != tc:
                    continue
                tel.lpn = m
                tel.lpn_ns = m.rx_ns
                if tel.att is not None and m.time_boot_ms == tel.att.time_boot_ms:
                    tel.paired = True
            elif mtype == "ODOMETRY" and self._truth is not None:
                if m.sysid != ts or m.compid != tc or m.frame_id != _LOCAL_NED:
                    continue
                self._truth.truth(m.time_usec * 1e-6, (m.x, m.y, m.z))
                self._truth.resolve(stats.track)

    def _ready_state(self, now_ns: int) -> tuple[VehicleState, int] | None:
        """The state to answer now (and its receive time), or None to keep waiting."""
        tel = self._tel
        att, lpn = tel.att, tel.lpn
        if att is None or lpn is None:
            return None
        t_ms = att.time_boot_ms
        if t_ms == tel.last_stepped_ms:
            return None
        if lpn.time_boot_ms != t_ms:
            if self.lockstep:
                return None
            # Real time: the matching LOCAL_POSITION_NED usually follows at once.
            if tel.paired and now_ns - tel.att_ns < 0.33 * self.period_s * 1e9:
                return None
        rx_ns = max(tel.att_ns, tel.lpn_ns)
        state = VehicleState(
            self._state_time_s(t_ms),
            (lpn.x, lpn.y, lpn.z),
            (lpn.vx, lpn.vy, lpn.vz),
            (att.roll, att.pitch, att.yaw),
            (att.rollspeed, att.pitchspeed, att.yawspeed),
        )
        return state, rx_ns

    # -- heartbeat / mode monitoring ------------------------------------------------------

    def _on_heartbeat(self, hb: VehicleStatus) -> None:
        """The autopilot's status after a heartbeat its gate believes
        (:class:`~ucfas_mav.mavlink.heartbeat_gate.HeartbeatGate`)."""
        if not self.flying or self._prog.done or self._aborting:
            return
        if time.monotonic() < self._mode.ok_after:
            return
        if not hb.armed:
            self._mode.disarmed_in_flight = True
        elif not self.ap.in_control_mode(hb.custom_mode):
            self._mode.lost = self.ap.mode_name(hb.custom_mode)
            self._mode.lost_custom = hb.custom_mode

    # -- one control step -----------------------------------------------------------------

    def _reference(self, t_vehicle_s: float) -> tuple[FlightPhase, ReferenceSample]:
        prog = self._prog
        plan, t_arm = prog.plan, prog.t_arm_s
        assert plan is not None and t_arm is not None
        tau = t_vehicle_s - t_arm
        if self.lockstep:
            # Plan time as a whole number of periods: the same flight whatever the step at
            # which arming was acknowledged (bit-identical runs in lockstep).
            k = round(tau / self.period_s)
            if abs(k * self.period_s - tau) < 1e-7:
                tau = k * self.period_us * 1e-6
        phase, ref = plan.sample(tau, t_arm)
        ov = prog.override
        if ov is not None:
            if tau < ov[1]:
                ref = retimed(ov[2].sample(tau - ov[0]), t_vehicle_s)
                phase = FlightPhase.RECOVER
            else:
                prog.override = None
        if tau >= plan.duration_s:
            prog.done = True
        return phase, ref

    def _plan_end_reached(self, state: VehicleState) -> bool:
        """At the plan's end: done only on a consistent on-ground state (never because the
        vehicle's clock says so); until then the touchdown reference is flown on, and past
        ``landing_timeout_s`` the flight is abandoned."""
        assert self._prog.plan is not None
        if on_ground(state, self._prog.plan.ground_down_m):
            return True
        now = state.time_s
        if self._prog.end_wait_s is None:
            self._prog.end_wait_s = now
            _LOG.warning(
                "plan ended but the vehicle is %.2f m above the ground at %.2f m/s: not disarming",
                self._prog.plan.ground_down_m - state.position_ned_m[2], math.hypot(*state.velocity_ned_mps),
            )
        elif now - self._prog.end_wait_s > self.config.envelope.landing_timeout_s:
            raise EnvelopeError(
                f"flight supervision: no on-ground state within {self.config.envelope.landing_timeout_s:g} s "
                "of the plan's end"
            )
        return False

    def _step(self, state: VehicleState, rx_ns: int) -> None:
        t0_ns = clock.host_time_ns()
        t0 = time.perf_counter()
        if self.flying:
            prog = self._prog
            if prog.t_arm_s is None:
                self._start_plan(state)
            phase, ref = self._reference(state.time_s)
            if prog.done and not self._plan_end_reached(state):
                prog.done = False  # the plan holds its touchdown point past its end
            if prog.done:
                phase, out = FlightPhase.LAND, _IDLE
            else:
                sup = prog.supervisor
                if sup is not None:
                    why = sup.check(phase, state, ref)
                    if why is not None:
                        raise EnvelopeError(
                            f"flight supervision: {why} at plan time {state.time_s - prog.t_arm_s:.2f} s"
                        )
                out = self.controller.compute(state, ref)
        else:
            phase = FlightPhase.PREFLIGHT
            ref = ReferenceSample(state.time_s, state.position_ned_m, yaw_rad=state.euler_rad[2])
            out = _IDLE
        t1 = time.perf_counter()
        sp = self.encoder.idle_setpoint(state) if out is _IDLE else self.encoder.setpoint(state, out.command)
        sent_ns = self.link.send_setpoint(sp, self._ts, self._tc)
        last, stats = self._last, self._stats
        last.setpoint = sp
        last.send_mono = time.monotonic()
        self.phase = phase
        rec = StepRecord(stats.steps, phase, state, ref, out, rx_ns, sent_ns, t1 - t0, (t0_ns - rx_ns) * 1e-9)
        stats.steps += 1
        self._note_sent(sent_ns, phase, state.time_s)
        if self.flying:
            stats.flight_steps += 1
            stats.latency.add((sent_ns - rx_ns) * 1e-9)
            stats.compute.add(t1 - t0)
            if phase is FlightPhase.TRACK:
                stats.track.add(
                    state.time_s,
                    state.position_ned_m,
                    ref.position_ned_m,
                    state.euler_rad[2],
                    ref.yaw_rad,
                    bool(out.limits & SATURATION_MASK),
                    out.command.thrust_n,
                    out.command.torque_frd_nm,
                )
                if self._truth is not None:
                    self._truth.pending.append((state.time_s, ref.position_ned_m))
                    self._truth.resolve(stats.track)
            if self._progress is not None and last.send_mono >= self._next_progress:
                self._next_progress = last.send_mono + 0.25
                err = math.dist(state.position_ned_m, ref.position_ned_m)
                assert self._prog.plan is not None and self._prog.t_arm_s is not None
                self._progress(phase, state.time_s - self._prog.t_arm_s, self._prog.plan.duration_s, err)
        if self._record is not None:
            self._record(rec)

    def _note_sent(self, sent_ns: int, phase: FlightPhase, state_time_s: float | None = None) -> None:
        """Setpoint-interval bookkeeping: the longest interval while armed on the host clock,
        the one ending with the first setpoint after the ARM acknowledgement included; and
        the periods without a setpoint between consecutive flight setpoints
        (:func:`setpoint_gap_periods`, on the clock that paces the loop: the host's in real
        time, the vehicle's, the states' times, in lockstep), as ``ucfas-mav analyze``
        counts them from the log. ``state_time_s``: vehicle time of the state a step
        answers (None for a fallback setpoint)."""
        iv = self._sent
        flying = self.flying
        prev = iv.prev_sent_ns
        iv.prev_sent_ns = sent_ns
        prev_t, iv.prev_step_time_s = iv.prev_step_time_s, state_time_s
        prev_flying, iv.prev_sent_flying = iv.prev_sent_flying, flying
        self._last.sent_since_accept += 1
        if iv.gap.add(sent_ns, flying):
            iv.max_gap_s = iv.gap.gap_s
            iv.max_gap_phase = phase.value
        if not flying or not prev:
            return
        interval_s = (sent_ns - prev) * 1e-9
        if not prev_flying:  # the first flight setpoint: the analysis starts its intervals there
            return
        if not self.lockstep:
            iv.setpoint_gaps += setpoint_gap_periods(interval_s, self.period_s)
        elif state_time_s is not None and prev_t is not None:
            iv.setpoint_gaps += setpoint_gap_periods(state_time_s - prev_t, self.period_s)

    def _start_plan(self, state: VehicleState) -> None:
        self._prog.t_arm_s = state.time_s
        # On the ground when armed by us: land where we took off; already armed (in the
        # air): the local origin's altitude, where PX4 and ArduPilot put home.
        ground = 0.0 if self._prog.armed_at_start else state.position_ned_m[2]
        self._prog.plan = FlightPlan(
            self.reference,
            state.position_ned_m,
            state.euler_rad[2],
            ground_down_m=ground,
            options=self.config.plan,
        )
        self.controller.reset()
        self._prog.supervisor = FlightSupervisor(self.config.envelope, ground)
        _LOG.info(
            "takeoff from (%.2f, %.2f, %.2f) m NED; plan %.1f s (track %.1f-%.1f s)", *state.position_ned_m,
            self._prog.plan.duration_s, self._prog.plan.track_start_s, self._prog.plan.track_end_s,
        )

    def _fallback_step(self, now: float) -> None:
        """One hold-level setpoint while the state is stale."""
        if self._fb.hold is None:
            last = self._last.state
            p = self.params
            fb = HoldLevel(
                p.mass_kg, p.gravity_mps2, p.inertia_kgm2, p.thrust_max_n, p.torque_max_nm, self.period_s
            )
            fb.start(last if last is not None else VehicleState(0.0, ZERO3, ZERO3, ZERO3, ZERO3))
            self._fb.hold = fb
            self._fb.started_mono = now
            self._fb.next_send_mono = now
            _LOG.warning("vehicle state stale for %.2f s: hold-level fallback setpoints",
                         now - self._last.state_mono)
        if now < self._fb.next_send_mono:
            return
        self._fb.next_send_mono += self.period_s
        if self._fb.next_send_mono < now:
            self._fb.next_send_mono = now + self.period_s
        t0_ns = clock.host_time_ns()
        pseudo, cmd = self._fb.hold.step()
        out = ControlOutput(cmd, Limit.NONE)
        sp = self.encoder.setpoint(pseudo, cmd)
        sent_ns = self.link.send_setpoint(sp, self._ts, self._tc)
        self._note_sent(sent_ns, FlightPhase.FALLBACK)
        self._last.setpoint = sp
        self._stats.fallback_steps += 1
        ref = ReferenceSample(pseudo.time_s, pseudo.position_ned_m, yaw_rad=pseudo.euler_rad[2])
        rec = StepRecord(
            self._stats.steps,
            FlightPhase.FALLBACK,
            pseudo,
            ref,
            out,
            t0_ns,
            sent_ns,
            0.0,
            now - self._last.state_mono,
        )
        self._stats.steps += 1
        self.phase = FlightPhase.FALLBACK
        if self._record is not None:
            self._record(rec)

    # -- the service routine (runs on every received batch) ------------------------------

    def service(self, msgs: list[Any]) -> None:
        """Take in telemetry, answer a ready state, handle timeouts. Called on every batch.

        Raises:
            ReentrancyError: called while a blocking wait of the autopilot receives (a control
                step nested inside a command to the autopilot).
        """
        if self.ap.waiting:
            raise ReentrancyError("a control step inside a blocking autopilot wait")
        if msgs:
            self._ingest(msgs)
        now_ns = clock.host_time_ns()
        ready = self._ready_state(now_ns)
        now = time.monotonic()
        if now >= self._timesync.next_mono:
            self._send_timesync(now)
        exchange = self._last
        if ready is not None:
            state, rx_ns = ready
            tel = self._tel
            tel.last_stepped_ms = tel.att.time_boot_ms
            if not state.is_finite():
                _LOG.warning("non-finite vehicle state at t = %.3f s ignored", state.time_s)
                return
            why = self._filter.check(state, rx_ns * 1e-9, exchange.sent_since_accept)
            if why is not None:
                self._rejected(state, why, now)
                return
            exchange.sent_since_accept = 0
            last = exchange.state
            if last is None or state.time_s != last.time_s:  # a re-delivered state is not fresh
                if self._fb.hold is not None:
                    self._recover_from_stale(state, now)
                exchange.state = state
                exchange.state_mono = now
            elif self._fb.hold is not None:
                return
            self._step(state, rx_ns)
            return
        age = now - exchange.state_mono
        if (
            self.lockstep
            and age > self.config.repoll_s
            and now - exchange.send_mono > self.config.repoll_s
        ):
            self._repoll()
        if age > self.config.repoll_s and self._watchdog is not None:
            reason = self._watchdog()
            if reason:
                raise FlightAbortError(reason)
        if self.flying and not self._prog.done and age > self.stale_s:
            if age > self.stale_s + self.config.stale_abort_s:
                limit = self.stale_s + self.config.stale_abort_s
                raise FlightAbortError(
                    f"no vehicle state for {age:.1f} s (limit {limit:.1f} s): link lost; flight abandoned"
                )
            self._fallback_step(now)

    def _send_timesync(self, now: float) -> None:
        """TIMESYNC request (tc1 = 0, ts1 = host wall time [ns]): PX4 answers with tc1 its clock
        [ns] and ts1 echoed (``src/modules/mavlink/mavlink_timesync.cpp``), ArduPilot likewise,
        the bundled vehicle too; the round trip is receive time minus ts1 on the host clock."""
        ts1 = clock.host_time_ns()
        self._timesync.request(now, ts1)
        self.link.send(self.link.mav.timesync_encode(0, ts1))

    def _rejected(self, state: VehicleState, why: str, now: float) -> None:
        """A state the plausibility check refused: counted, logged at most once a second."""
        if now >= self._last.next_reject_log:
            self._last.next_reject_log = now + 1.0
            _LOG.warning("implausible vehicle state at t = %.3f s rejected (%s; %s rejected so far)",
                         state.time_s, why.replace("_", " "), self._filter.rejected_total)

    def _repoll(self) -> None:
        """Lockstep: ask for the state group again; re-send the last setpoint if it was lost."""
        self._last.send_mono = time.monotonic()
        self.ap.request_message(_ATTITUDE)
        self._tel.att = None  # the answer re-delivers the pair
        if self._last.setpoint is not None:
            # If the vehicle still sits at the state we answered, it will send that state
            # again: forget that we answered it so the step is recomputed and re-sent.
            self._tel.last_stepped_ms = -1

    def _recover_from_stale(self, state: VehicleState, now: float) -> None:
        _LOG.warning("vehicle state back after %.2f s; rejoining the plan", now - self._last.state_mono)
        self._fb.hold = None
        self._rejoin(state)

    def _rejoin(self, state: VehicleState) -> None:
        if self._prog.plan is None or self._prog.t_arm_s is None or self._prog.done:
            return
        tau = state.time_s - self._prog.t_arm_s
        end = tau + self.config.recovery_s
        _, target = self._prog.plan.sample(end)
        trans = recovery_transition(
            state.position_ned_m, state.velocity_ned_mps, state.euler_rad[2], target, self.config.recovery_s
        )
        self._prog.override = (tau, end, trans)
        self.controller.reset()

    # -- the flight -------------------------------------------------------------------

    def _receive(self, timeout_s: float) -> None:
        """One received batch: to the autopilot (status, ACKs, parameters), then to the control loop.

        With a command under way the batch ends at the message that answers it (the rest
        comes with the next batch), so the step at which the answer takes effect does not
        depend on how the vehicle packed its datagrams (in lockstep, where a flight starts).
        """
        pending = self._pending
        self.service(self.ap.pump(timeout_s, pending.arrived if pending is not None else None))

    def _loop(
        self, done: Callable[[], bool], pending: CommandRequest | HeartbeatRequest | None = None
    ) -> None:
        """The one receive loop: every control step of the flight runs from here, at one stack depth.

        ``done()`` is checked before each batch. ``pending``: a command to the autopilot under
        way (a request this loop advances: ``done`` is usually its ``poll``), which shortens the
        wait to its next deadline. Commands are never blocking calls that receive on their own.
        """
        if pending is not None:
            self._pending = pending
        try:
            while not done():
                timeout = self._timeout()
                if self._pending is not None:
                    timeout = min(timeout, self._pending.wait_s())
                self._receive(timeout)
        finally:
            if pending is not None:
                self._pending = None

    def _timeout(self) -> float:
        if self._fb.hold is not None:
            return max(0.0, min(self._fb.next_send_mono - time.monotonic(), self.period_s))
        if (
            not self.lockstep
            and self._tel.paired
            and self._tel.att is not None
            and self._tel.att.time_boot_ms != self._tel.last_stepped_ms
        ):
            return max(0.0, 0.33 * self.period_s - (clock.host_time_ns() - self._tel.att_ns) * 1e-9)
        return 0.02

    def run(self) -> FlightResult:
        """Fly the plan; never raises for flight faults (they are in the result).

        While it runs, the interpreter's thread switch interval is lowered to 0.1 ms so a
        state arriving while the recorder's writer thread holds the GIL waits at most that
        long (the default 5 ms would show up directly in the loop latency), and the objects
        made during set-up are frozen out of the garbage collector. In real time the loop
        thread runs at ``config.realtime_priority`` (SCHED_FIFO) where the OS allows it.

        BLAS runs single-threaded meanwhile: the plan's and the recovery transitions' small
        linear solves gain nothing from threads, and OpenBLAS worker threads started from (or
        waited on by) the SCHED_FIFO loop thread spin and get preempted at the wrong priority:
        that stalled the first armed step (plan construction) by up to 0.13 s here.
        """
        blas = threadpool_limits(limits=1, user_api="blas")
        switch = sys.getswitchinterval()
        sys.setswitchinterval(min(switch, 0.0001))
        gc.collect()
        gc.freeze()  # set-up objects out of the collector's way: shorter pauses in the loop
        fifo = not self.lockstep and set_fifo_priority(self.config.realtime_priority)
        try:
            return self._run()
        finally:
            if fifo:
                set_fifo_priority(0)
            sys.setswitchinterval(switch)
            gc.unfreeze()
            blas.restore_original_limits()

    def _run(self) -> FlightResult:
        self._stats.wall_start = time.monotonic()
        reason = ""
        try:
            self._preflight()
            self._fly()
            self._finish()
            self._check_tracking_flown()
            code, message = EXIT_OK, "flight complete: landed and disarmed"
        except EnvelopeError as exc:
            reason = str(exc)
            _LOG.error(reason)
            try:
                action = self._safe_action()
            except KeyboardInterrupt:
                action = "safe action interrupted"
            _LOG.warning(action)
            code, message = EXIT_ABORTED, f"{exc}; {action}"
        except FlightAbortError as exc:
            code, message = exc.exit_code, str(exc)
            reason = message
            _LOG.error(message)
        except HandshakeError as exc:
            code, message = EXIT_HANDSHAKE, str(exc)
            reason = message
            _LOG.error(message)
            if self.flying:
                code = EXIT_ABORTED
        except KeyboardInterrupt:
            self._stats.wall_end = time.monotonic()
            code, message = EXIT_INTERRUPTED, self._interrupted()
        if self._stats.wall_end is None:
            self._stats.wall_end = time.monotonic()
        result = self._result(code, message)
        result.abort_reason = reason
        return result

    def _preflight(self) -> None:
        ap = self.ap
        self._prog.armed_at_start = ap.status.armed
        _LOG.info("streaming setpoints (%s, %g Hz)", "lockstep" if self.lockstep else "real time",
                  1e6 / self.period_us)
        ap.request_message(_ATTITUDE)
        self._last.send_mono = time.monotonic()
        start = time.monotonic()
        first_t: list[float] = []

        def streamed() -> bool:
            if self._last.state is None:
                return False
            if not first_t:
                first_t.append(self._last.state.time_s)
            return self._last.state.time_s - first_t[0] >= self.config.preflight_s

        def streaming() -> bool:
            if streamed():
                return True
            if time.monotonic() - start > 10.0 + self.config.preflight_s:
                raise HandshakeError("the vehicle sends no ATTITUDE / LOCAL_POSITION_NED stream")
            return False

        self._loop(streaming)
        req = ap.request_control_mode(guided_nogps=self.config.guided_nogps)
        self._loop(req.poll, req)
        res = req.result()
        name = ap.control_mode_name(guided_nogps=self.config.guided_nogps)
        _LOG.info("%s accepted (attempts %s)", name, res.attempts)
        req = ap.request_arm()
        self._loop(req.poll, req)
        req.result()
        _LOG.info("armed")
        self.encoder.reset_rate_loop()  # the autopilot's loop starts now (integrator cleared)
        self.flying = True
        self._mode.ok_after = time.monotonic() + 0.5

    def _fly(self) -> None:
        self._loop(self._flight_done)

    def _flight_done(self) -> bool:
        """Between batches of the flight: disarm and mode checks, the re-engagement under way."""
        if self._mode.disarmed_in_flight:
            raise FlightAbortError(
                "the vehicle was disarmed in flight (by its pilot or a failsafe); flight abandoned"
            )
        if self._mode.reengage is not None:
            if self._mode.reengage.poll():
                self._reengaged()
        elif self._mode.lost is not None:
            self._handle_mode_lost()
        return self._prog.done and self._mode.reengage is None

    def _handle_mode_lost(self) -> None:
        mode = self._mode.lost
        self._mode.lost = None
        ident = self.setup.identity
        failsafe_hold = ident.flavor is Flavor.PX4 and self._mode.lost_custom == _PX4_AUTO_LOITER
        if not failsafe_hold:
            raise FlightAbortError(
                f"the vehicle left {'OFFBOARD' if ident.flavor is Flavor.PX4 else 'GUIDED'} "
                f"for {mode}: control handed back to the vehicle, bridge stopped"
            )
        if self._stats.reengagements >= self.config.reengage_limit:
            raise FlightAbortError(
                f"the vehicle fell back to {mode} {self._stats.reengagements + 1} times (setpoints lost); "
                "giving up"
            )
        name = self.ap.control_mode_name(guided_nogps=self.config.guided_nogps)
        _LOG.warning("vehicle in failsafe %s (setpoints lost?): re-engaging %s", mode, name)
        self._mode.ok_after = math.inf  # heartbeats during the request still show the failsafe
        self._mode.reengage = self.ap.request_control_mode(guided_nogps=self.config.guided_nogps)
        self._pending = self._mode.reengage

    def _reengaged(self) -> None:
        """The re-engagement request is done: back in the control mode (or its refusal raised)."""
        req, self._mode.reengage, self._pending = self._mode.reengage, None, None
        assert req is not None
        req.result()
        self._stats.reengagements += 1
        self._mode.lost = None
        self._mode.ok_after = time.monotonic() + 0.5
        if self._last.state is not None:
            self._rejoin(self._last.state)
        name = self.ap.control_mode_name(guided_nogps=self.config.guided_nogps)
        _LOG.info("%s re-engaged; rejoining the plan", name)

    def _check_tracking_flown(self) -> None:
        """A plan that reached its end without tracking is no success: fewer accepted TRACK
        samples than half the track's duration at :data:`MIN_TRACK_SAMPLE_RATE_HZ` (or the
        control rate, if lower) means the states were rejected or stale through it (the
        vehicle diverged and the bridge flew recovery transitions), so the run ends with exit 3."""
        plan = self._prog.plan
        if plan is None:
            return
        track_s = plan.track_end_s - plan.track_start_s
        needed = int(0.5 * track_s * min(self.config.rate_hz, MIN_TRACK_SAMPLE_RATE_HZ))
        got = self._stats.track.samples
        if got < needed:
            raise FlightAbortError(
                f"flight incomplete: {got} tracking samples accepted over the {track_s:.1f} s "
                f"track (at least {needed} expected; states rejected or stale); landed and disarmed"
            )

    def _finish(self) -> None:
        """Touchdown done: idle setpoints and disarm (forced only if surely on the ground)."""
        _LOG.info("touchdown: disarming")
        req = self.ap.request_disarm(require_accepted=False)
        self._loop(req.poll, req)
        res = req.result()
        if not res.accepted:
            s = self._last.state
            on_ground = (
                s is not None
                and self._prog.plan is not None
                and abs(s.position_ned_m[2] - self._prog.plan.ground_down_m) < 0.15
                and math.hypot(*s.velocity_ned_mps) < 0.3
            )
            if not on_ground:
                raise FlightAbortError(
                    "the vehicle refused to disarm and does not appear to be on the ground"
                )
            _LOG.warning("disarm refused on the ground: forcing")
            req = self.ap.request_disarm(force=True)
            self._loop(req.poll, req)
            req.result()
        # The ACK says the command was taken; the heartbeat shows the state (and puts the
        # disarm in the log's mode timeline before the log closes).
        seen = self.ap.request_armed_state(False)
        self._loop(seen.poll, seen)
        if not seen.result():
            _LOG.warning("no HEARTBEAT showing the vehicle disarmed within 1.5 s of the disarm ACK")

    def _safe_action(self) -> str:
        """After an envelope violation. The bundled vehicle: hold-level setpoints for
        ``safe_hold_s`` (restarted from every accepted state), then LAND and wait for the
        disarm, levelling on while the LAND is acknowledged. PX4 / ArduPilot: stop streaming
        and leave the vehicle to its offboard-loss failsafe, as for Ctrl-C."""
        self._aborting = True
        ident = self.setup.identity
        if not ident.bundled:
            if ident.flavor is Flavor.PX4:
                return (
                    "stopped streaming setpoints; PX4 applies its offboard-loss failsafe (COM_OBL_RC_ACT) "
                    "after COM_OF_LOSS_T"
                )
            return "stopped streaming setpoints; ArduPilot levels and holds after GUID_TIMEOUT"
        p = self.params
        hold = HoldLevel(
            p.mass_kg, p.gravity_mps2, p.inertia_kgm2, p.thrust_max_n, p.torque_max_nm, self.period_s
        )
        hold.start(self._last.state or VehicleState(0.0, ZERO3, ZERO3, ZERO3, ZERO3))
        seen = [self._last.state]

        def level(msgs: list[Any]) -> None:
            if msgs:
                self._ingest(msgs)
            ready = self._ready_state(clock.host_time_ns())
            if ready is not None:
                state, rx_ns = ready
                self._tel.last_stepped_ms = self._tel.att.time_boot_ms
                if (
                    state.is_finite()
                    and self._filter.check(state, rx_ns * 1e-9, self._last.sent_since_accept) is None
                ):
                    self._last.sent_since_accept = 0
                    self._last.state = state
            if self._last.state is not seen[0]:
                seen[0] = self._last.state
                hold.start(self._last.state)
            self._send_hold(hold)

        deadline = time.monotonic() + self.config.safe_hold_s
        while time.monotonic() < deadline:
            level(self.ap.pump(self.period_s))
        try:
            req = self.ap.request_land()
            while not req.poll():
                level(self.ap.pump(min(self.period_s, req.wait_s()), req.arrived))
            res = req.result()
        except HandshakeError as exc:
            return f"hold-level, then LAND not acknowledged ({exc}): stopped streaming"
        if not res.accepted:
            return "hold-level, then LAND refused: stopped streaming"
        deadline = time.monotonic() + self.config.land_wait_s
        while time.monotonic() < deadline and self.ap.status.armed:
            self.ap.pump(0.1)
        if self.ap.status.armed:
            return f"hold-level, then LAND commanded; still armed after {self.config.land_wait_s:g} s"
        return "hold-level, then LAND commanded: landed and disarmed"

    def _send_hold(self, hold: HoldLevel) -> None:
        """One hold-level setpoint, recorded as a FALLBACK step."""
        t0_ns = clock.host_time_ns()
        pseudo, cmd = hold.step()
        sp = self.encoder.setpoint(pseudo, cmd)
        sent_ns = self.link.send_setpoint(sp, self._ts, self._tc)
        self._note_sent(sent_ns, FlightPhase.FALLBACK)
        self._stats.fallback_steps += 1
        if self._record is not None:
            ref = ReferenceSample(pseudo.time_s, pseudo.position_ned_m, yaw_rad=pseudo.euler_rad[2])
            self._record(
                StepRecord(
                    self._stats.steps,
                    FlightPhase.FALLBACK,
                    pseudo,
                    ref,
                    ControlOutput(cmd, Limit.NONE),
                    t0_ns,
                    sent_ns,
                    0.0,
                    0.0,
                )
            )
        self._stats.steps += 1

    def _interrupted(self) -> str:
        ident = self.setup.identity
        if not self.flying:
            return "interrupted before takeoff: stopped streaming (vehicle still disarmed)"
        if ident.bundled:
            _LOG.warning("interrupted: commanding LAND")
            try:
                res = self.ap.complete(self.ap.request_land())
                if res.accepted and self.config.land_wait_s > 0:
                    print(
                        "interrupted: landing (Ctrl-C again to stop waiting)...", file=sys.stderr, flush=True
                    )
                    deadline = time.monotonic() + self.config.land_wait_s
                    while time.monotonic() < deadline and self.ap.status.armed:
                        self.ap.pump(0.1)
                msg = (
                    "interrupted: LAND commanded"
                    + (" and landed" if not self.ap.status.armed else "")
                    + f" ({'accepted' if res.accepted else 'refused'})"
                )
            except (KeyboardInterrupt, HandshakeError):
                msg = "interrupted: LAND commanded; stopped waiting"
        elif ident.flavor is Flavor.PX4:
            msg = (
                "interrupted: stopped streaming setpoints; PX4 applies its offboard-loss failsafe "
                "(COM_OBL_RC_ACT) after COM_OF_LOSS_T"
            )
        else:
            msg = "interrupted: stopped streaming setpoints; ArduPilot levels and holds after GUID_TIMEOUT"
        # the outcome of the flight: logged as its error line, which the command prints once
        _LOG.error(msg)
        return msg

    def _result(self, code: int, message: str) -> FlightResult:
        if self._truth is not None:
            self._truth.resolve(self._stats.track)
        metrics = self._stats.track.result()
        flight_time = 0.0
        if self._prog.t_arm_s is not None and self._last.state is not None:
            flight_time = self._last.state.time_s - self._prog.t_arm_s
        c = self.link.counters
        enc = self.encoder.counters
        return FlightResult(
            exit_code=code,
            message=message,
            steps=self._stats.steps,
            metrics=metrics,
            latency_s=self._stats.latency,
            compute_s=self._stats.compute,
            link_rtt_s=self._timesync.rtt_s,
            max_setpoint_gap_s=self._sent.max_gap_s,
            max_setpoint_gap_phase=self._sent.max_gap_phase,
            missed_periods=self._stats.missed_periods,
            state_gaps=self._stats.state_gaps,
            superseded_states=self._stats.superseded_states,
            setpoint_gaps=self._sent.setpoint_gaps,
            fallback_steps=self._stats.fallback_steps,
            reengagements=self._stats.reengagements,
            flight_time_s=flight_time,
            loop_wall_s=(self._stats.wall_end or time.monotonic()) - self._stats.wall_start,
            counters={
                "rx_frames": c.rx_frames,
                "tx_frames": c.tx_frames,
                "rx_bad": c.rx_bad,
                "rx_bad_signature": c.rx_bad_signature,
                "rx_truncated": c.rx_truncated,
                "rx_foreign": c.rx_foreign,
                "setpoints_clamped": enc.clamped,
                "setpoints_nonfinite": enc.nonfinite,
                "states_rejected": self._filter.rejected_total,
                **{f"states_rejected_{k}": v for k, v in self._filter.rejected.items()},
                "states_reanchored": self._filter.reanchored,
                "heartbeats_out_of_sequence": self.ap.heartbeat_gate.out_of_sequence,
            },
        )
