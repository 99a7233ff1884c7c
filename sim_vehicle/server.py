"""The bundled vehicle's main loop: physics, modes, setpoints, services and telemetry.

One thread, one socket. Two timing modes:

Real time (default)
    Physics steps of 1/physics_rate (rounded to whole microseconds) follow the wall clock;
    streams go out at their rates in sim time (= wall time); a setpoint takes effect at
    the physics step in which it arrives (zero-order hold). The SET_ATTITUDE_TARGET rate
    loop runs every SIM_CTRL_RATE period.

    Schedule: a stream falls due at the physics step that reaches its due time; that
    step's deadline is ``anchor + k * dt`` on the monotonic clock in integer nanoseconds
    (no drift). The loop sleeps in ``select`` (timer slack 1 us; a message wakes it and
    is handled at once) until :data:`RT_SPIN_MARGIN_NS` before the deadline, spins the
    rest, steps the physics up to the wall clock and sends the streams due at the newest
    step as one datagram at once: each period's state group on its own. Streams fire on
    their interval's grid in sim time (multiples of the interval; a newly set interval
    fires at the next step), so ATTITUDE and LOCAL_POSITION_NED with the same interval
    share time_boot_ms. Catch-up policy: the vehicle never sends a late period's group
    together with the next one. If a wake-up finds the due state group
    :data:`RT_MAX_BEHIND_PERIODS` (1) of its periods or more behind the wall clock, the
    physics of the missed steps runs (sim time stays wall time), only the newest
    period's group goes out, and the overrun is counted (``realtime_overruns``,
    ``realtime_skipped_groups`` in ``--stats-json``). Behind by more than
    ``_MAX_CATCHUP_STEPS`` physics steps (a stall: debugger, suspended process), sim time
    is re-anchored to the wall clock instead (``realtime_stalls``). The loop thread asks
    for SCHED_FIFO priority ``ServerOptions.realtime_priority`` (default 10; an autopilot
    has its own hardware: the client's processes must not delay it), kept only where the
    OS allows it and only while the loop's busy share stays under
    :data:`RT_PRIORITY_MAX_LOAD_PERMILLE`.

Lockstep (``--lockstep``)
    The control period P is the ATTITUDE interval (default 4000 us). Time stands still at
    0 until the first setpoint (HEARTBEAT still flows at 1 Hz of wall clock; commands and
    parameters are served). Every SET_ACTUATOR_CONTROL_TARGET / SET_ATTITUDE_TARGET
    addressed to the vehicle (right target; signed when signing is on) advances exactly
    one period: n = max(1, round(P * physics_rate)) physics steps of P / n with the new
    setpoint (a refused setpoint, e.g. NaN, still advances, with the previous setpoint
    held); then every other stream due at the new sim time is sent, and last the state
    group: ATTITUDE and LOCAL_POSITION_NED with the same time_boot_ms (LOCAL_POSITION_NED
    every period when its interval <= P, else at its own rate). The initial state group
    (time 0) goes out when a client first writes, and on every REQUEST_MESSAGE for
    ATTITUDE. After a client has streamed setpoints, ``lockstep_timeout_s`` of wall clock
    without a setpoint (heartbeats and commands do not count) makes the vehicle free-run
    in real time until setpoints resume (so a vanished controller still meets the
    offboard-loss failsafe). Identical input streams give identical output streams
    (apart from HEARTBEAT, which follows the wall clock). A new client address gets the
    initial state group again. Setpoints and the mode machine use sim time (OFFBOARD's
    one-second stream, COM_OF_LOSS_T, GUID_TIMEOUT are sim seconds).

Either mode sends all frames of a loop iteration (in lockstep: of one period) as one UDP
datagram of whole MAVLink frames, as PX4 does.

SET_ATTITUDE_TARGET body rates fly through the autopilot's own rate loop, run at every
physics step (one gyro sample each) with the setpoint held: PX4's (gyro and D-term
low-passes, ``RateControl``, yaw-torque low-pass, control allocation, THR_MDL_FAC) on the PX4
profile, ArduCopter's (INS_GYRO_FILTER, the three AC_PID rate controllers, AP_MotorsMatrix
mixing, MOT_THST_EXPO) on the ArduPilot profile, with those autopilots' parameter names and
default gains (:mod:`sim_vehicle.rate_control`); the motor signals drive speed-linear ESCs
(rotor speed = w_min + signal (w_max - w_min)). Only as an explicit opt-in
(``--rate-loop ideal``, parameter SIM_RATE_IDEAL = 1) is the loop deadbeat over one control
period (:meth:`ucfas_mav.control.px4_cascade.RateGains.one_period`: torque = J (w_sp - w) / P +
w x J w, computed at the start of each period and held): a client that inverts
w_sp = w + P J^-1 (tau - w x J w) then gets exactly tau (within the torque limits). The
vehicle's own modes (hold, takeoff, land, level) fly the PX4-style cascade
(:class:`ucfas_mav.control.px4_cascade.FlightController`) at the physics rate.
"""

from __future__ import annotations

import ctypes
import enum
import gc
import json
import math
import sys
import time
import traceback
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np

from sim_vehicle import rate_control as rc
from sim_vehicle.battery import Battery
from sim_vehicle.config import VehicleConfig
from sim_vehicle.mavlink_io import ImpairedTransport, LinkCounters, MavEndpoint, mavlink2
from sim_vehicle.modes import EVENTS_KEPT, FORCE_MAGIC, Behaviour, ModeMachine, Profile, Timeouts
from sim_vehicle.plant import Plant
from sim_vehicle.services import (
    INT8,
    INT16,
    INT32,
    CommandArgs,
    CommandResult,
    CommandRouter,
    FirmwareVersion,
    ParamDef,
    ParamStore,
    autopilot_version,
    f32,
    statustext,
    timesync_reply,
)
from sim_vehicle.telemetry import (
    BUILDERS,
    DEFAULT_INTERVALS_US,
    HEARTBEAT_INTERVAL_US,
    HOME_ALT_AMSL_M,
    LOCKSTEP_ATTITUDE_INTERVAL_US,
    MIN_INTERVAL_US,
    MSG_ATTITUDE,
    MSG_HEARTBEAT,
    MSG_LOCAL_POSITION_NED,
    MSG_ODOMETRY,
    StreamScheduler,
    TelemetrySnapshot,
)
from ucfas_mav.control import px4_cascade as fc
from ucfas_mav.core.frames import euler_zyx_to_quat
from ucfas_mav.core.rt import set_fifo_priority

M = mavlink2
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

SYSTEM_ID = 1
COMPONENT_ID = 1
#: Rate loops the SET_ATTITUDE_TARGET body-rate path can fly (:class:`ServerOptions`).
RATE_LOOPS = ("autopilot", "ideal")
#: Bound on SET_ATTITUDE_TARGET body-rate setpoints [rad/s] (720 deg/s, PX4 MC_ACRO_R_MAX).
RATE_SETPOINT_MAX_RADPS = 4.0 * math.pi
#: Message ids that must be signed when signing is on (setpoints, commands, mode, PARAM_SET).
PROTECTED_IDS = frozenset(
    {
        M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET,
        M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
        M.MAVLINK_MSG_ID_COMMAND_LONG,
        M.MAVLINK_MSG_ID_COMMAND_INT,
        M.MAVLINK_MSG_ID_SET_MODE,
        M.MAVLINK_MSG_ID_PARAM_SET,
        M.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED,
        M.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT,
    }
)
_ATT_IGNORE = 128
_THRUST_IGNORE = 64
_THRUST_BODY_SET = 32
_RATES_IGNORE = 7
#: Firmware the vehicle reports and acts as by default (AUTOPILOT_VERSION, ``--autopilot-version``):
#: the current stable PX4 (PX4-Autopilot ``docs/en/releases/1.17.md`` carries the Stable badge).
DEFAULT_PX4_VERSION = "1.17.0"
DEFAULT_ARDUCOPTER_VERSION = "4.6.3"
#: ArduCopter GUID_OPTIONS bit 3: SET_ATTITUDE_TARGET thrust is thrust, not a climb rate.
GUID_OPTIONS_THRUST = 8
_ID_QUAT: Quat = (1.0, 0.0, 0.0, 0.0)
_ZERO: Vec3 = (0.0, 0.0, 0.0)
#: Real time: a wake-up more than this many physics steps behind the wall clock is a stall
#: (debugger, suspended process): sim time is re-anchored (slows down) instead of catching up.
_MAX_CATCHUP_STEPS = 250
#: Real time: ``select`` sleeps until this long before a deadline, the rest is spun [ns]
#: (measured wake-up lateness of select here with timer slack 1 us: p50 17 us, p99 30 us).
RT_SPIN_MARGIN_NS = 100_000
#: Real time: a state group that falls this many of its periods (or more) behind the wall
#: clock is skipped, not sent late: only the newest period's group goes out (an overrun).
RT_MAX_BEHIND_PERIODS = 1
#: PARAM_REQUEST_LIST: values sent per pass of the loop (PX4 over UDP: 20 per
#: MavlinkParametersManager::send() call; 3 on a serial radio).
PARAM_LIST_BURST = 20
#: PARAM_REQUEST_LIST: wall time between two passes [s] (PX4's mavlink loop runs about every 1 ms).
PARAM_LIST_PASS_S = 0.001


#: Ranges of wire fields command parameters end up in (MESSAGE_INTERVAL.message_id is uint16,
#: interval_us int32; MAVLink 2 message ids are 24 bit; custom_mode is uint32).
_MSG_ID_INTERVAL_MAX = 0xFFFF
_MSG_ID_MAX = 0xFFFFFF
_INT32_MAX = 0x7FFFFFFF
_UINT32_MAX = 0xFFFFFFFF


def _wire_int(value: float, lo: int, hi: int) -> int | None:
    """``value`` as an int if it is finite and, truncated toward zero, within [lo, hi]; else None."""
    if not math.isfinite(value):
        return None
    v = int(value)
    return v if lo <= v <= hi else None


def set_timer_slack_ns(slack_ns: int) -> bool:
    """Linux: this thread's timer slack [ns] (default 50 us), so ``select`` wakes on time.

    Returns False where unsupported (nothing changes then).
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(slack_ns), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


_PR_SET_TIMERSLACK = 29
#: Lockstep behind a lossy link: wall time the vehicle lets the rest of a client's answer
#: arrive before it runs on past the earliest time that answer could arrive [s].
_LINK_ANSWER_GRACE_S = 0.0005
#: Lockstep behind a lossy link: vehicle time the vehicle runs on without a state group
#: reaching the client before it waits for the client anyway [us].
_LINK_MAX_RUNAHEAD_US = 1_000_000
#: Real time under SCHED_FIFO: a busy share above this (per mille of one second, waits and
#: spins excluded) drops the loop back to SCHED_OTHER (a runaway never hogs a core).
RT_PRIORITY_MAX_LOAD_PERMILLE = 500


class SetpointKind(enum.Enum):
    ACTUATOR = "actuator"
    RATES = "rates"
    ATTITUDE = "attitude"


@dataclass(frozen=True, slots=True)
class Setpoint:
    """The latest accepted client setpoint.

    Attributes:
        kind: which message it came from (and how it flies).
        thrust_norm: throttle [0, 1] (thrust = thrust_norm * UCF_THR_MAX).
        torque_norm: normalized FRD torque [-1, 1] per axis (ACTUATOR).
        rates_frd_radps: body-rate setpoint FRD [rad/s] (RATES).
        quat_frd_to_ned: attitude setpoint (ATTITUDE).
        climb_rate_mps: ArduCopter climb-rate mode: the vertical speed up [m/s] a climb-rate
            loop turns into thrust (None: ``thrust_norm`` is the thrust).
    """

    kind: SetpointKind
    thrust_norm: float
    torque_norm: Vec3 = _ZERO
    rates_frd_radps: Vec3 = _ZERO
    quat_frd_to_ned: Quat = _ID_QUAT
    climb_rate_mps: float | None = None


#: Marks a setpoint message the autopilot drops without a trace (counted in ``ignored_setpoints``).
_IGNORED = object()


@dataclass(slots=True)
class ServerOptions:
    """How the vehicle runs.

    Attributes:
        lockstep: lockstep timing (else real time).
        lockstep_timeout_s: wall-clock silence after which a lockstep vehicle free-runs [s]
            (2 s: a client descheduled on a loaded machine, seen silent for 0.9 s, is not a
            vanished one; a free run would make the flight depend on the machine's load).
        profile: PX4 or ArduPilot.
        physics_rate_hz: physics rate [Hz] (None: the config's).
        quiet: no event lines on stderr.
        rate_loop: what flies SET_ATTITUDE_TARGET body rates: ``autopilot`` (default: the
            autopilot's own rate loop, :mod:`sim_vehicle.rate_control`) or ``ideal`` (the
            deadbeat inversion of the rigid body over one control period; parameter
            SIM_RATE_IDEAL = 1 selects it at run time too).
        autopilot_version: the PX4 / ArduCopter version reported in AUTOPILOT_VERSION and
            acted as (None: :data:`DEFAULT_PX4_VERSION` / :data:`DEFAULT_ARDUCOPTER_VERSION`).
        bundled_identity: report the bundled vehicle's vendor/product ids and keep its
            thrust/torque path (SET_ACTUATOR_CONTROL_TARGET) on whatever the version; False
            (``--identity autopilot``): ids 0 / 0 as PX4 SITL, and the message does what that
            autopilot version does with it (PX4 <= 1.13 acts on it; PX4 >= 1.14 and
            ArduCopter ignore it).
        param_overrides: (name, value) set at start-up (``--param``), read-only ones too.
        realtime_priority: real time only: SCHED_FIFO priority (1-99) the loop asks for, so
            the vehicle keeps its schedule like an autopilot on its own hardware whatever
            the client's processes do; 0 = normal scheduling. Refused by the OS (not root,
            no CAP_SYS_NICE / RLIMIT_RTPRIO): normal scheduling, nothing else changes.
            Dropped again if the loop's busy share exceeds
            :data:`RT_PRIORITY_MAX_LOAD_PERMILLE`. Lockstep never changes it.
    """

    lockstep: bool = False
    lockstep_timeout_s: float = 2.0
    profile: Profile = Profile.PX4
    physics_rate_hz: float | None = None
    quiet: bool = True
    realtime_priority: int = 10
    rate_loop: str = "autopilot"
    autopilot_version: str | None = None
    bundled_identity: bool = True
    param_overrides: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        if self.rate_loop not in RATE_LOOPS:
            raise ValueError(f"rate loop must be one of {', '.join(RATE_LOOPS)}, got {self.rate_loop!r}")
        if not 0 <= self.realtime_priority <= 99:
            raise ValueError(f"real-time priority must be in [0, 99], got {self.realtime_priority}")
        FirmwareVersion.parse(self.firmware_text)  # ValueError on a malformed version

    @property
    def firmware_text(self) -> str:
        if self.autopilot_version is not None:
            return self.autopilot_version
        return DEFAULT_PX4_VERSION if self.profile is Profile.PX4 else DEFAULT_ARDUCOPTER_VERSION


@dataclass(slots=True)
class VehicleStats:
    """What the vehicle did, written by ``--stats-json`` and summarized in a STATUSTEXT on exit.

    Real-time schedule (see the module docstring): ``realtime_overruns`` wake-ups that found
    the state group at least :data:`RT_MAX_BEHIND_PERIODS` periods behind the wall clock,
    ``realtime_skipped_groups`` state groups skipped by them, ``realtime_late_max_us`` the
    worst wake-up lateness after a stream deadline [us], ``realtime_stalls`` re-anchorings of
    sim time after a stall longer than ``_MAX_CATCHUP_STEPS`` physics steps,
    ``realtime_priority`` the SCHED_FIFO priority the loop got (0: normal scheduling).
    ``ignored_setpoints``: SET_ATTITUDE_TARGETs the autopilot drops without a trace (PX4:
    THROTTLE_IGNORE without thrust_body, a zero or non-finite quaternion, rates without roll
    and pitch; ArduCopter: outside a guided mode). ``actuator_targets_ignored``:
    SET_ACTUATOR_CONTROL_TARGETs accepted and ignored (PX4 >= 1.14, ArduCopter).
    """

    link: LinkCounters
    sim_time_s: float = 0.0
    wall_time_s: float = 0.0
    lockstep_periods: int = 0
    physics_steps: int = 0
    setpoints_applied: int = 0
    commands: int = 0
    commands_unsupported: int = 0
    invalid_setpoints: int = 0
    ignored_setpoints: int = 0
    actuator_targets_ignored: int = 0
    pings_answered: int = 0
    params_refused: int = 0
    param_list_requests: int = 0
    params_unknown: int = 0
    free_run_episodes: int = 0
    realtime_overruns: int = 0
    realtime_skipped_groups: int = 0
    realtime_late_max_us: int = 0
    realtime_stalls: int = 0
    realtime_priority: int = 0
    plant_nonfinite_commands: int = 0
    plant_nonfinite_state_resets: int = 0
    plant_rate_clamps: int = 0
    state_finite: bool = True
    link_impairment: dict[str, dict[str, int]] | None = None
    events_total: int = 0
    exit_reason: str = ""
    events: deque[str] = field(default_factory=lambda: deque(maxlen=EVENTS_KEPT))

    def as_dict(self) -> dict[str, object]:
        d: dict[str, object] = {
            f.name: getattr(self, f.name) for f in fields(self) if f.name not in ("link", "events")
        }
        d["counters"] = self.link.as_dict()
        d["events"] = list(self.events)
        return d


class VehicleServer:
    """The simulated autopilot: one instance per process (see the module docstring).

    Args:
        config: the vehicle's physical configuration.
        endpoint: the MAVLink endpoint (transport + parser).
        options: timing and profile.
        log: where event lines go (None: nowhere).
    """

    def __init__(
        self,
        config: VehicleConfig,
        endpoint: MavEndpoint,
        options: ServerOptions,
        log: Callable[[str], None] | None = None,
    ) -> None:
        self.config = config
        self.endpoint = endpoint
        self.options = options
        self.counters = endpoint.counters
        self.stats = VehicleStats(link=self.counters)
        self._log = log
        self.profile = options.profile
        phys = options.physics_rate_hz if options.physics_rate_hz is not None else config.physics_rate_hz
        if not (math.isfinite(phys) and 10.0 <= phys <= 100_000.0):
            raise ValueError(f"physics rate must be in [10, 100000] Hz, got {phys}")
        self.physics_rate_hz = float(phys)
        self.rt_dt_us = max(1, round(1e6 / self.physics_rate_hz))
        self.plant = Plant(config)
        self.plant.reset()
        self.battery = Battery()
        self.firmware = FirmwareVersion.parse(options.firmware_text)
        #: SET_ACTUATOR_CONTROL_TARGET acts: the bundled identity, or PX4 <= 1.13 (PX4 PR #20837
        #: removed the actuator_controls interface in v1.14; ArduCopter has no handler).
        self.actuator_path = self.profile is Profile.PX4 and (
            options.bundled_identity or not self.firmware.at_least(1, 14)
        )
        self.flight = fc.FlightController(config)
        self.timeouts = Timeouts()
        self.modes = ModeMachine(self.profile, self.timeouts)
        defaults = dict(DEFAULT_INTERVALS_US)
        if options.lockstep:
            defaults[MSG_ATTITUDE] = LOCKSTEP_ATTITUDE_INTERVAL_US
            defaults[MSG_ODOMETRY] = LOCKSTEP_ATTITUDE_INTERVAL_US
        self.streams = StreamScheduler(defaults)
        self.heartbeat_interval_us = HEARTBEAT_INTERVAL_US
        self.t_us = 0
        self.rt_ctrl_period_us = 4000
        self.params = self._make_params()
        self.thr_max_n = self.params.get("UCF_THR_MAX")
        self.trq_max_nm = (
            self.params.get("UCF_TRQ_MAX_X"),
            self.params.get("UCF_TRQ_MAX_Y"),
            self.params.get("UCF_TRQ_MAX_Z"),
        )
        self._rate_ctrl: fc.RateController | None = None
        self._rate_loop: rc.Px4RateLoop | rc.ArduCopterRateLoop | None = None
        self._rate_ctrl_period_us = 0
        self.setpoint: Setpoint | None = None
        self._held_torque: Vec3 = _ZERO
        self._next_ctrl_us = 0
        # Behaviour bookkeeping.
        self._behaviour = Behaviour.IDLE
        self._epoch = -1
        self._hold_target: Vec3 = _ZERO
        self._hold_yaw = 0.0
        self._takeoff_from: Vec3 = _ZERO
        self._takeoff_goal: Vec3 | None = None
        self._takeoff_alt_m = 2.5
        self._takeoff_t0_s = 0.0
        self._target: tuple[Quat, Vec3, float, int] = (_ID_QUAT, _ZERO, 0.0, _ATT_IGNORE | _RATES_IGNORE)
        # Lockstep bookkeeping.
        self._lockstep_started = False
        self._free_running = not options.lockstep
        self._last_setpoint_wall = 0.0
        self._anchor_ns = time.monotonic_ns()
        self._anchor_us = 0
        self._peer_generation = 0
        self._busy_s = 0.0
        self._load_window_start = time.monotonic()
        self._load_permille = 0
        self._events_sent = 0
        self._param_list_index = -1
        self._param_list_next_s = 0.0
        self.stop_requested = False
        # Lossy link (sim_vehicle.link_impairment): its clock, and the lockstep barrier on it.
        tr = endpoint.transport
        self._link = tr if isinstance(tr, ImpairedTransport) else None
        self._link_on_vehicle_time = False
        self._link_base_us = 0
        self._link_wall_ref_ns = time.monotonic_ns()
        self._link_t_ref_us = 0
        self._link_sub_us = 0
        self._link_waiting = False
        self._link_grace = False
        #: The newest state group the client answered inside a period (no barrier for it at its end).
        self._link_answered_ms = -1
        self._link_runahead_us = 0
        if self._link is not None:
            self._link.clock_us = self._link_clock_us
            # Lockstep: vehicle time stands still until the first setpoint, so there is no
            # clock to delay the handshake on; the link model starts with that setpoint.
            self._link.bypass = options.lockstep
        self._router = self._make_router()
        for name, value in options.param_overrides:
            if name not in self.params:
                raise ValueError(f"--param {name}: no such parameter")
            res = self.params.set(name, value, self.params.param_type(name), force=True)
            if not res.accepted:
                raise ValueError(f"--param {name}={value:g}: {res.reason}")
        self.thr_max_n = self.params.get("UCF_THR_MAX")
        self._handlers: dict[int, Callable[[object], None]] = {
            M.MAVLINK_MSG_ID_PING: self._on_ping,
            M.MAVLINK_MSG_ID_SET_ACTUATOR_CONTROL_TARGET: self._on_actuator_target,
            M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: self._on_attitude_target,
            M.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command,
            M.MAVLINK_MSG_ID_COMMAND_INT: self._on_command,
            M.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self._on_param_request_list,
            M.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self._on_param_request_read,
            M.MAVLINK_MSG_ID_PARAM_SET: self._on_param_set,
            M.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
            M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: self._on_mission_request_list,
            M.MAVLINK_MSG_ID_HEARTBEAT: lambda _m: None,
        }

    # ================================================================ parameters
    def _make_params(self) -> ParamStore:
        cfg = self.config
        tx, ty, tz = cfg.max_torque_nm
        jx, jy, jz = cfg.inertia_kgm2
        bat = self.battery.config
        ro = True
        defs = [
            ParamDef("UCF_THR_MAX", cfg.max_thrust_n, ro),
            ParamDef("UCF_TRQ_MAX_X", tx, ro),
            ParamDef("UCF_TRQ_MAX_Y", ty, ro),
            ParamDef("UCF_TRQ_MAX_Z", tz, ro),
            ParamDef("UCF_MASS", cfg.mass_kg, ro),
            ParamDef("UCF_IXX", jx, ro),
            ParamDef("UCF_IYY", jy, ro),
            ParamDef("UCF_IZZ", jz, ro),
            ParamDef("UCF_GRAVITY", cfg.gravity_mps2, ro),
            # The Quad-X geometry (centre to rotor axis, k_m / k_f [m]), which ArduPilot's own
            # parameters do not give.
            ParamDef("UCF_ARM_LEN", cfg.arm_length_m, ro),
            ParamDef("UCF_YAW_RATIO", cfg.yaw_moment_ratio_m, ro),
            ParamDef("MPC_THR_HOVER", cfg.hover_throttle, ro),
            ParamDef("SIM_LOCKSTEP", 1 if self.options.lockstep else 0, ro, param_type=INT32),
            ParamDef("SIM_PHYS_RATE", self.physics_rate_hz, ro),
            ParamDef("SIM_CTRL_RATE", self._ctrl_rate_hz(), False, 1.0, 1000.0, self._on_ctrl_rate),
            ParamDef("MIS_TAKEOFF_ALT", 2.5, False, 0.3, 100.0),
            ParamDef("MPC_TKO_SPEED", 1.5, False, 0.2, 5.0),
            ParamDef("MPC_LAND_SPEED", 0.7, False, 0.2, 3.0),
            ParamDef("COM_DISARM_LAND", 2.0, False, 0.0, 60.0, self._sync_timeouts),
            # The battery (PX4 battery_params.c names; ArduPilot's BATT_* differ, one set serves both).
            ParamDef("BAT1_N_CELLS", bat.cells, ro, param_type=INT32),
            ParamDef("BAT1_CAPACITY", bat.capacity_ah * 1000.0, ro),
            ParamDef("BAT1_V_CHARGED", bat.v_charged_cell_v, ro),
            ParamDef("BAT1_V_EMPTY", bat.v_empty_cell_v, ro),
            ParamDef("BAT1_R_INTERNAL", bat.internal_resistance_ohm, ro),
        ]
        if self.profile is Profile.PX4:
            defs += [
                ParamDef("MAV_SYS_ID", SYSTEM_ID, ro, param_type=INT32),
                ParamDef("COM_OF_LOSS_T", 1.0, False, 0.05, 60.0, self._sync_timeouts),
                ParamDef("UCF_FS_HOLD_T", 5.0, False, 0.0, 600.0, self._sync_timeouts),
            ]
        else:
            defs += [
                ParamDef("SYSID_THISMAV", SYSTEM_ID, ro, param_type=INT16),
                ParamDef("GUID_TIMEOUT", 3.0, False, 0.1, 60.0, self._sync_timeouts),
                # ArduCopter defaults (mode_guided.cpp GUID_OPTIONS 0; AC_WPNav WPNAV_SPEED_UP
                # 250 cm/s, WPNAV_SPEED_DN 150 cm/s).
                ParamDef("GUID_OPTIONS", 0, False, 0, 2**31 - 1, param_type=INT32),
                ParamDef("WPNAV_SPEED_UP", 250.0, False, 10.0, 1000.0),
                ParamDef("WPNAV_SPEED_DN", 150.0, False, 10.0, 500.0),
                ParamDef("MOT_THST_HOVER", cfg.hover_throttle, ro),
                # Quad-X (AP_Motors_Class.h: MOTOR_FRAME_QUAD 1, MOTOR_FRAME_TYPE_X 1), AP_Int8.
                ParamDef("FRAME_CLASS", 1, ro, param_type=INT8),
                ParamDef("FRAME_TYPE", 1, ro, param_type=INT8),
                # The rate loop runs once per physics step (ArduCopter/Parameters.cpp: AP_Int16).
                ParamDef("SCHED_LOOP_RATE", round(self.physics_rate_hz), ro, param_type=INT16),
            ]
        defs += self._rate_loop_param_defs()
        store = ParamStore(defs, bytewise=self.profile is Profile.PX4)
        self.params = store
        self._sync_timeouts(0.0)
        return store

    # ------------------------------------------------------------- rate loop
    def airframe_rate_params(self) -> rc.Px4RateParams:
        """PX4's default rate-loop parameters, with THR_MDL_FAC set for this vehicle's motors.

        The motors are speed-linear (rotor speed = w_min + signal (w_max - w_min)), so the
        airframe's THR_MDL_FAC is :func:`sim_vehicle.rate_control.speed_linear_esc_factor`
        (1.0 for w_min = 0), as a tuned PX4 airframe would set it; PX4's own default is 0.
        """
        cfg = self.config
        fac = rc.speed_linear_esc_factor(cfg.rotor_speed_min_radps, cfg.rotor_speed_max_radps)
        return rc.Px4RateParams(thr_mdl_fac=fac)

    def airframe_rotors(self) -> tuple[rc.Rotor, ...]:
        """The vehicle's rotors as CA_ROTOR* describe them: CT is the thrust range above idle [N]."""
        cfg = self.config
        ct = cfg.rotor_thrust_max_n - cfg.rotor_thrust_min_n
        return rc.quad_x_rotors(cfg.arm_length_m, ct, cfg.yaw_moment_ratio_m)

    def airframe_arducopter_params(self) -> rc.ArduCopterRateParams:
        """ArduCopter's default rate PIDs, MOT_THST_EXPO set for this vehicle's motors (as THR_MDL_FAC)."""
        cfg = self.config
        expo = rc.speed_linear_esc_factor(cfg.rotor_speed_min_radps, cfg.rotor_speed_max_radps)
        return rc.ArduCopterRateParams(thst_expo=expo)

    def _rate_loop_param_defs(self) -> list[ParamDef]:
        ideal = 1.0 if self.options.rate_loop == "ideal" else 0.0
        defs = [ParamDef("SIM_RATE_IDEAL", ideal, False, 0.0, 1.0, self._on_rate_param)]
        if self.profile is Profile.ARDUPILOT:
            for name, value in self.airframe_arducopter_params().as_params().items():
                lo, hi = rc.AC_PARAM_RANGES[name]
                defs.append(ParamDef(name, value, False, lo, hi, self._on_rate_param))
            # AC_PID's slew limiter (SMAX, default 0 = off) is not modelled: only 0 is accepted.
            defs += [ParamDef(f"ATC_RAT_{ax}_SMAX", 0.0, False, 0.0, 0.0) for ax in ("RLL", "PIT", "YAW")]
            return defs
        for name, value in self.airframe_rate_params().as_params().items():
            lo, hi = rc.PARAM_RANGES[name]
            defs.append(ParamDef(name, value, False, lo, hi, self._on_rate_param))
        for i, r in enumerate(self.airframe_rotors()):
            defs += [
                ParamDef(f"CA_ROTOR{i}_PX", r.px_m, False, -100.0, 100.0, self._on_rate_param),
                ParamDef(f"CA_ROTOR{i}_PY", r.py_m, False, -100.0, 100.0, self._on_rate_param),
                ParamDef(f"CA_ROTOR{i}_CT", r.ct_n, False, 0.0, 100.0, self._on_rate_param),
                ParamDef(f"CA_ROTOR{i}_KM", r.km_m, False, -1.0, 1.0, self._on_rate_param),
            ]
        return defs

    def _on_rate_param(self, _value: float) -> None:
        self._rate_loop = None  # rebuilt from the parameters at the next rate-loop step

    def _current_rate_params(self) -> tuple[rc.Px4RateParams, tuple[rc.Rotor, ...]]:
        p = self.params
        rp = rc.Px4RateParams.from_params({n: p.get(n) for n in rc.Px4RateParams().as_params()})
        rotors = tuple(
            rc.Rotor(p.get(f"CA_ROTOR{i}_PX"), p.get(f"CA_ROTOR{i}_PY"), p.get(f"CA_ROTOR{i}_CT"),
                     p.get(f"CA_ROTOR{i}_KM"))
            for i in range(4)
        )
        return rp, rotors

    def _autopilot_rate_loop(self, sample_hz: float) -> rc.Px4RateLoop | rc.ArduCopterRateLoop:
        if self.profile is Profile.ARDUPILOT:
            ac = self._rate_loop
            if ac is None or ac.sample_hz != sample_hz:
                p = self.params
                prm = rc.ArduCopterRateParams.from_params(
                    {n: p.get(n) for n in rc.ArduCopterRateParams().as_params()}
                )
                new = rc.ArduCopterRateLoop(prm, self.airframe_rotors(), sample_hz)
                if isinstance(ac, rc.ArduCopterRateLoop):  # a parameter change keeps the integrators
                    for old_pid, new_pid in zip(ac.pids, new.pids, strict=True):
                        new_pid.integrator = old_pid.integrator
                self._rate_loop = ac = new
            return ac
        loop = self._rate_loop
        if not isinstance(loop, rc.Px4RateLoop) or loop.sample_hz != sample_hz:
            rp, rotors = self._current_rate_params()
            if isinstance(loop, rc.Px4RateLoop) and loop.allocator.rotors == rotors:
                integral = list(loop.rate_control.integral)
                loop = rc.Px4RateLoop(rp, rotors, sample_hz)
                loop.rate_control.integral = integral  # a parameter change keeps the integrator
            else:
                try:
                    loop = rc.Px4RateLoop(rp, rotors, sample_hz)
                except (ValueError, np.linalg.LinAlgError):
                    loop = rc.Px4RateLoop(rp, self.airframe_rotors(), sample_hz)
            self._rate_loop = loop
        return loop

    @property
    def rate_loop_ideal(self) -> bool:
        """The body-rate path flies the deadbeat inversion (SIM_RATE_IDEAL = 1)."""
        return self.params.get("SIM_RATE_IDEAL") >= 0.5

    def _rates_physics(self, n: int, dt_s: float) -> None:
        """n physics steps of the body-rate path through the autopilot's rate loop (one per gyro sample)."""
        sp = self.setpoint
        plant = self.plant
        loop = self._autopilot_rate_loop(1.0 / dt_s)
        cfg = self.config
        kf = cfg.rotor_thrust_coeff_nps2
        w0 = cfg.rotor_speed_min_radps
        dw = cfg.rotor_speed_max_radps - w0
        rates_sp = sp.rates_frd_radps  # type: ignore[union-attr]
        thrust = sp.thrust_norm  # type: ignore[union-attr]
        climb = sp.climb_rate_mps  # type: ignore[union-attr]
        f_min = cfg.rotor_thrust_min_n
        f_range = cfg.rotor_thrust_max_n - f_min
        wrench = plant.rotors.wrench
        for _ in range(n):
            s = plant.measured()
            if climb is not None:
                # ArduCopter's climb-rate thrust, as the collective relative thrust the allocator takes.
                thrust = (0.25 * self._climb_rate_thrust_n(dt_s, climb) - f_min) / f_range
            sig = loop.step(s.rates_frd_radps, rates_sp, thrust, plant.on_ground)
            f = [kf * (w0 + x * dw) ** 2 for x in sig]
            t, tx, ty, tz = wrench((f[0], f[1], f[2], f[3]))
            plant.step(dt_s, t, (tx, ty, tz))

    def _sync_timeouts(self, _value: float) -> None:
        p = self.params
        t = self.timeouts
        t.disarm_after_land_s = p.get("COM_DISARM_LAND")
        if "COM_OF_LOSS_T" in p:
            t.offboard_loss_s = p.get("COM_OF_LOSS_T")
            t.failsafe_hold_s = p.get("UCF_FS_HOLD_T")
        if "GUID_TIMEOUT" in p:
            t.guided_timeout_s = p.get("GUID_TIMEOUT")

    def _ctrl_rate_hz(self) -> float:
        if self.options.lockstep:
            return 1e6 / self.streams.interval_us(MSG_ATTITUDE)
        return 1e6 / self.rt_ctrl_period_us

    def _on_ctrl_rate(self, rate_hz: float) -> None:
        """PARAM_SET SIM_CTRL_RATE: the period is whole microseconds; the echo is the rate in effect."""
        period = max(MIN_INTERVAL_US, round(1e6 / rate_hz))
        if self.options.lockstep:
            self.streams.set_interval_us(MSG_ATTITUDE, period, self.t_us)
            if self.streams.interval_us(MSG_ODOMETRY) > 0:  # ground truth at the control period
                self.streams.set_interval_us(MSG_ODOMETRY, period, self.t_us)
        else:
            self.rt_ctrl_period_us = period
        self.params.set_internal("SIM_CTRL_RATE", 1e6 / period)

    @property
    def control_period_us(self) -> int:
        """Lockstep: the ATTITUDE interval; real time: the SIM_CTRL_RATE period [us]."""
        if self.options.lockstep:
            return self.streams.interval_us(MSG_ATTITUDE)  # type: ignore[return-value]
        return self.rt_ctrl_period_us

    def _rate_controller(self) -> fc.RateController:
        period = self.control_period_us
        if self._rate_ctrl is None or period != self._rate_ctrl_period_us:
            self._rate_ctrl = fc.RateController(
                self.config.inertia_kgm2, self.trq_max_nm, fc.RateGains.one_period(period * 1e-6)
            )
            self._rate_ctrl_period_us = period
        return self._rate_ctrl

    # ================================================================ lossy link
    def _link_clock_us(self) -> int:
        """The lossy link's clock [us]: vehicle time while lockstep runs, else the wall clock."""
        if self._link_on_vehicle_time:
            return self._link_base_us + self.t_us + self._link_sub_us - self._link_t_ref_us
        return self._link_base_us + (time.monotonic_ns() - self._link_wall_ref_ns) // 1000

    def _link_rebase(self, vehicle_time: bool) -> None:
        """Switch the link clock between vehicle and wall time, continuously."""
        if self._link is None or vehicle_time == self._link_on_vehicle_time:
            return
        now = self._link_clock_us()
        self._link_base_us = now
        self._link_wall_ref_ns = time.monotonic_ns()
        self._link_t_ref_us = self.t_us + self._link_sub_us
        self._link_on_vehicle_time = vehicle_time
        self._link.clock_is_wall = not vehicle_time
        self._link.bypass = False
        # What is in flight was timed on the other clock: it arrives now, so that the
        # lockstep flight after the switch does not depend on wall-clock timing before it.
        self._link.down.expedite(now)
        self._link.up.expedite(now)

    def _link_deliver(self) -> None:
        """Lockstep, inside a period: hand over the client datagrams due at this physics step."""
        link = self._link
        if link is None or link.up.next_due_us() is None:
            return
        link.auto_pull = False
        try:
            msgs = self.endpoint.receive()
        finally:
            link.auto_pull = True
        for m in msgs:
            self.handle(m)

    def _link_release_mid_period(self) -> None:
        """Lockstep with a lossy link, inside a period: release the vehicle->client datagrams
        due at this physics step; when a new state group reaches the client, wait for its
        answer here, as a real vehicle's clock would not stop but the client would answer
        before the next state arrives. (Released only at period ends, two state groups
        whose delays straddle a period boundary reach the client together and it answers
        only the newer: at 100 Hz with 10 +- 2 ms a third of the states were superseded.)"""
        link = self._link
        assert link is not None
        before = link.newest_state_ms
        link.release()
        if link.newest_state_ms <= before:
            return
        link.up_sent_us = link.newest_state_due_us
        deadline = time.monotonic() + self.options.lockstep_timeout_s
        answered = False
        while not self.stop_requested:
            link.pull()
            if link.take_response():
                answered = True
                break
            left = deadline - time.monotonic()
            if left <= 0.0:
                break
            link.inner.wait(min(left, 0.05))
        if not answered:
            return  # the period ends; the lockstep barrier and its timeout take over from there
        self._link_answered_ms = link.newest_state_ms
        self._last_setpoint_wall = time.monotonic()
        # The rest of the client's answer (a command right after the setpoint) may still be on
        # its way: let it in before the vehicle passes the earliest time it could arrive.
        up = link.impairment.up
        earliest = link.newest_state_due_us + max(0, up.latency_us - up.jitter_us)
        if self._link_clock_us() + self.control_period_us > earliest:
            link.inner.wait(_LINK_ANSWER_GRACE_S)
            link.pull()
        else:
            self._link_grace = True

    def _link_lockstep_tick(self) -> None:
        """Lockstep with a lossy link: one period, then wait for the client only if it got a
        new state group (else it has nothing to answer: the vehicle runs on at once)."""
        link = self._link
        assert link is not None
        if self._link_grace:
            # The client may still be sending the rest of its answer (a command right after
            # the setpoint): before the vehicle passes the earliest time it could arrive,
            # let it in, so its arrival time does not depend on the wall clock.
            up = link.impairment.up
            earliest = link.newest_state_due_us + max(0, up.latency_us - up.jitter_us)
            if self._link_clock_us() + self.control_period_us > earliest:
                self._link_grace = False
                link.inner.wait(_LINK_ANSWER_GRACE_S)
                link.up_sent_us = link.newest_state_due_us
                link.pull()
        before = link.newest_state_ms
        self.advance_period()
        self._link_runahead_us += self.control_period_us
        if link.newest_state_ms > max(before, self._link_answered_ms):
            self._link_waiting = True
            self._link_runahead_us = 0
            self._last_setpoint_wall = time.monotonic()
        elif self._link_runahead_us >= _LINK_MAX_RUNAHEAD_US:
            # A second of vehicle time without a state reaching the client: wait for it
            # (it repolls or falls back); the lockstep timeout then applies as usual.
            self._link_waiting = True
            self._link_runahead_us = 0
            self._last_setpoint_wall = time.monotonic()

    # ================================================================== events
    def _event(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        self.stats.events.append(f"{self.t_us * 1e-6:.3f} {text}")
        self.stats.events_total += 1
        if self._log is not None:
            self._log(f"sim-vehicle: t={self.t_us * 1e-6:.3f} s: {text}")
        self.endpoint.send(statustext(severity, text))

    def _flush_mode_events(self) -> None:
        mm = self.modes
        new = mm.events_total - self._events_sent
        if new <= 0:
            return
        self._events_sent = mm.events_total
        ev = mm.events
        for text in list(ev)[max(0, len(ev) - new) :]:
            sev = M.MAV_SEVERITY_WARNING if ("lost" in text or "failsafe" in text) else M.MAV_SEVERITY_INFO
            self._event(text, sev)

    # ================================================================= sending
    def send_heartbeat(self) -> None:
        m = self.modes
        hb = M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, m.autopilot, m.base_mode, m.custom_mode, m.system_status, 3
        )
        ep = self.endpoint
        if self._link is not None and ep._batch is not None:
            # Behind the lossy link the wall-clock heartbeat travels alone: riding in a period's
            # datagram it would change where that datagram splits, and so the seeded draws.
            ep.flush()
            ep.send(hb)
            ep.flush()
            ep.begin_batch()
            return
        ep.send(hb)

    def snapshot(self) -> TelemetrySnapshot:
        """The vehicle's published state now."""
        s = self.plant.measured()
        t_s = self.t_us * 1e-6
        q, rates_sp, thrust_sp, mask = self._target
        return TelemetrySnapshot(
            time_us=self.t_us,
            position_ned_m=s.position_ned_m,
            velocity_ned_mps=s.velocity_ned_mps,
            specific_force_frd_mps2=s.specific_force_frd_mps2,
            quat_frd_to_ned=s.quat_frd_to_ned,
            euler_rad=s.euler_rad,
            rates_frd_radps=s.rates_frd_radps,
            armed=self.modes.armed,
            landed_state=self.modes.landed_state(self.plant.on_ground, t_s),
            motor_outputs=self.plant.rotor_outputs_normalized,
            target_quat=q if mask & _ATT_IGNORE == 0 else s.quat_frd_to_ned,
            target_rates_frd_radps=rates_sp,
            target_thrust=thrust_sp,
            target_type_mask=mask,
            load_permille=0 if self.options.lockstep else self._load_permille,
            prearm_ok=self.modes.prearm_ok(self.plant.on_ground, t_s),
            battery_voltage_v=self.battery.voltage_v,
            battery_current_a=self.battery.current_a,
            battery_remaining=self.battery.remaining,
            battery_consumed_mah=self.battery.consumed_ah * 1000.0,
            truth=self.plant.state(),
        )

    def send_streams(self, ids: list[int], snap: TelemetrySnapshot | None = None) -> None:
        if not ids:
            return
        snap = snap or self.snapshot()
        send = self.endpoint.send
        for mid in ids:
            send(BUILDERS[mid](snap))

    def send_due_streams(self) -> None:
        """Every stream due now; in lockstep the state group goes last."""
        due = self.streams.due(self.t_us)
        if not due:
            return
        if self.options.lockstep and not self._free_running:
            tail = [mid for mid in (MSG_ATTITUDE, MSG_LOCAL_POSITION_NED) if mid in due]
            due = [mid for mid in due if mid not in (MSG_ATTITUDE, MSG_LOCAL_POSITION_NED)] + tail
        self.send_streams(due)

    def send_state_group(self) -> None:
        """ATTITUDE and LOCAL_POSITION_NED for the current time (same time_boot_ms)."""
        self.send_streams([MSG_ATTITUDE, MSG_LOCAL_POSITION_NED])

    # ================================================================= physics
    def _update_behaviour(self) -> None:
        t_s = self.t_us * 1e-6
        self.modes.update(t_s, self.plant.on_ground)
        b = self.modes.behaviour(t_s)
        if b is not self._behaviour or self.modes.epoch != self._epoch:
            self._enter(b)
        self._flush_mode_events()

    def _enter(self, b: Behaviour) -> None:
        s = self.plant.measured()
        self._behaviour = b
        self._epoch = self.modes.epoch
        self._hold_target = s.position_ned_m
        if b is Behaviour.HOLD and self._takeoff_goal is not None:
            self._hold_target = self._takeoff_goal  # hold where the takeoff was going
        self._takeoff_goal = None
        self._hold_yaw = s.euler_rad[2]
        if b is Behaviour.TAKEOFF:
            self._takeoff_from = s.position_ned_m
            self._takeoff_t0_s = self.t_us * 1e-6
        if b in (Behaviour.HOLD, Behaviour.LEVEL_HOLD, Behaviour.TAKEOFF, Behaviour.LAND):
            self.flight.reset()
        elif b is Behaviour.SETPOINT:
            if self._rate_loop is not None:
                self._rate_loop.reset()
            self._control_tick()

    def _command(self, dt_s: float, t_s: float) -> tuple[float, Vec3]:
        """(thrust [N], torque FRD [N m]) for one physics step under the current behaviour."""
        b = self._behaviour
        if b is Behaviour.IDLE:
            self._target = (_ID_QUAT, _ZERO, 0.0, _ATT_IGNORE | _RATES_IGNORE)
            return 0.0, _ZERO
        if b is Behaviour.SETPOINT:
            sp = self.setpoint
            if sp is None:
                return 0.0, _ZERO
            if sp.kind is SetpointKind.ACTUATOR:
                return sp.thrust_norm * self.thr_max_n, self._held_torque
            if sp.kind is SetpointKind.RATES:
                if sp.climb_rate_mps is not None:
                    return self._climb_rate_thrust_n(dt_s, sp.climb_rate_mps), self._held_torque
                return sp.thrust_norm * self.thr_max_n, self._held_torque
            s = self.plant.measured()
            thrust_n = sp.thrust_norm * self.thr_max_n
            if sp.climb_rate_mps is not None:
                thrust_n = self._climb_rate_thrust_n(dt_s, sp.climb_rate_mps)
            out = self.flight.attitude_control(dt_s, s, sp.quat_frd_to_ned, thrust_n)
            self._target = (sp.quat_frd_to_ned, out.rates_sp_frd_radps, sp.thrust_norm, 0)
            return out.thrust_n, out.torque_frd_nm
        s = self.plant.measured()
        landed = self.plant.on_ground
        if b is Behaviour.HOLD:
            if landed and self._hold_target[2] >= -0.05:
                self._target = (_ID_QUAT, _ZERO, 0.0, _ATT_IGNORE | _RATES_IGNORE)
                return 0.0, _ZERO
            sp_pos = fc.PositionSetpoint(self._hold_target, yaw_rad=self._hold_yaw)
            out = self.flight.position_control(dt_s, s, sp_pos, s.acceleration_ned_mps2)
        elif b is Behaviour.LEVEL_HOLD:
            if landed and self._hold_target[2] >= -0.05:
                self._target = (_ID_QUAT, _ZERO, 0.0, _ATT_IGNORE | _RATES_IGNORE)
                return 0.0, _ZERO
            # ArduPilot's "level and hold": roll/pitch level, climb rate zero (no position loop).
            vx, vy, _ = s.velocity_ned_mps
            sp_pos = fc.PositionSetpoint(
                self._hold_target,
                (vx, vy, 0.0),
                yaw_rad=self._hold_yaw,
                control_xy_position=False,
                control_z_position=False,
            )
            att = self.flight.position.compute(
                dt_s, s.position_ned_m, s.velocity_ned_mps, sp_pos, s.acceleration_ned_mps2, self._hold_yaw
            )
            level = euler_zyx_to_quat(0.0, 0.0, self._hold_yaw)
            out = self.flight.attitude_control(dt_s, s, level, att.thrust_n)
            out = fc.CascadeOutput(
                out.thrust_n,
                out.torque_frd_nm,
                out.rates_sp_frd_radps,
                fc.AttitudeSetpoint(level, att.thrust_n),
            )
        elif b is Behaviour.TAKEOFF:
            x0, y0, z0 = self._takeoff_from
            z_goal = -self._takeoff_alt_m
            v = self.params.get("MPC_TKO_SPEED")
            z_t = max(z_goal, min(z0, 0.0) - v * (t_s - self._takeoff_t0_s))
            vff = -v if z_t > z_goal else 0.0
            sp_pos = fc.PositionSetpoint((x0, y0, z_t), (0.0, 0.0, vff), yaw_rad=self._hold_yaw)
            out = self.flight.position_control(dt_s, s, sp_pos, s.acceleration_ned_mps2)
            if z_t <= z_goal and abs(s.position_ned_m[2] - z_goal) < 0.1 and abs(s.velocity_ned_mps[2]) < 0.3:
                self._takeoff_goal = (x0, y0, z_goal)
                self.modes.takeoff_done()
        else:  # LAND
            if landed:
                self._target = (_ID_QUAT, _ZERO, 0.0, _ATT_IGNORE | _RATES_IGNORE)
                return 0.0, _ZERO
            x, y, _ = self._hold_target
            v = self.params.get("MPC_LAND_SPEED")
            sp_pos = fc.PositionSetpoint(
                (x, y, 0.0), (0.0, 0.0, v), yaw_rad=self._hold_yaw, control_z_position=False
            )
            out = self.flight.position_control(dt_s, s, sp_pos, s.acceleration_ned_mps2)
        att = out.attitude_sp
        q_sp = att.quat_frd_to_ned if att is not None else s.quat_frd_to_ned
        self._target = (q_sp, out.rates_sp_frd_radps, out.thrust_n / self.thr_max_n, 0)
        return out.thrust_n, out.torque_frd_nm

    def _climb_rate_thrust_n(self, dt_s: float, climb_rate_mps: float) -> float:
        """ArduCopter's climb-rate mode of SET_ATTITUDE_TARGET: collective thrust [N] from the
        vertical velocity loop (the vehicle's own PI on the climb-rate error, acceleration up
        over the tilt: T = m (g + a_up) / cos(tilt)), bounded to the position controller's range.

        The climb rate is held over a control period like the rest of the setpoint; the loop's
        integrator is the flight controller's, reset on every behaviour change.
        """
        s = self.plant.measured()
        pc = self.flight.position
        g = pc.gains
        err = -climb_rate_mps - s.velocity_ned_mps[2]  # NED down error
        ii = pc.vel_integral_mps2
        ii[2] = max(-pc.gravity_mps2, min(pc.gravity_mps2, ii[2] + g.vel_i_z * err * dt_s))
        az = g.vel_p_z * err + ii[2]
        _, x, y, _ = s.quat_frd_to_ned
        cos_tilt = max(0.5, 1.0 - 2.0 * (x * x + y * y))  # R33: body z against NED z
        thrust = pc.mass_kg * (pc.gravity_mps2 - az) / cos_tilt
        return max(g.thrust_min_frac * pc.max_thrust_n, min(g.thrust_max_frac * pc.max_thrust_n, thrust))

    def _control_tick(self) -> None:
        """Start of a control period: the rate-setpoint path computes and holds its torque."""
        sp = self.setpoint
        if self._behaviour is not Behaviour.SETPOINT or sp is None:
            return
        if sp.kind is SetpointKind.RATES:
            if self.rate_loop_ideal:
                s = self.plant.measured()
                self._held_torque = self._rate_controller().compute(
                    sp.rates_frd_radps, s.rates_frd_radps, self.control_period_us * 1e-6
                )
            self._target = (_ID_QUAT, sp.rates_frd_radps, sp.thrust_norm, _ATT_IGNORE)
        elif sp.kind is SetpointKind.ACTUATOR:
            tn = sp.torque_norm
            tm = self.trq_max_nm
            self._held_torque = (tn[0] * tm[0], tn[1] * tm[1], tn[2] * tm[2])
            self._target = (_ID_QUAT, _ZERO, sp.thrust_norm, _ATT_IGNORE | _RATES_IGNORE)

    def _physics(self, n: int, dt_s: float, t0_s: float) -> None:
        plant = self.plant
        b = self._behaviour
        if (
            b is Behaviour.SETPOINT
            and self.setpoint is not None
            and self.setpoint.kind is SetpointKind.RATES
            and not self.rate_loop_ideal
        ):
            self._rates_physics(n, dt_s)
        elif b is Behaviour.IDLE or (
            b is Behaviour.SETPOINT
            and self.setpoint is not None
            and self.setpoint.kind is not SetpointKind.ATTITUDE
            and self.setpoint.climb_rate_mps is None
        ):
            thrust, torque = self._command(dt_s, t0_s)
            step = plant.step
            for _ in range(n):
                step(dt_s, thrust, torque)
        else:
            for k in range(n):
                thrust, torque = self._command(dt_s, t0_s + k * dt_s)
                plant.step(dt_s, thrust, torque)
        self.stats.physics_steps += n
        # The battery follows the rotors at the end of the call (one load per control period).
        self.battery.step_rotors(n * dt_s, plant.rotor_speeds_radps, self.config.rotor_thrust_coeff_nps2)

    def advance_period(self) -> None:
        """Lockstep: one control period with the current setpoint, then the due streams."""
        period = self.control_period_us
        n = max(1, round(period * 1e-6 * self.physics_rate_hz))
        self._update_behaviour()
        self._control_tick()
        if self._link is None:
            self._physics(n, period * 1e-6 / n, self.t_us * 1e-6)
        else:  # client datagrams take effect at the physics step they arrive in
            dt_s = period * 1e-6 / n
            t0_s = self.t_us * 1e-6
            for k in range(n):
                self._link_sub_us = period * k // n
                self._link_deliver()
                self._physics(1, dt_s, t0_s + k * dt_s)
                if k < n - 1:
                    self._link_sub_us = period * (k + 1) // n
                    self._link_release_mid_period()
            self._link_sub_us = 0
        self.t_us += period
        self.stats.lockstep_periods += 1
        self._update_behaviour()
        self.send_due_streams()
        if self.endpoint._batch is not None:  # this period's answer goes out now
            self.endpoint.flush()
            self.endpoint.begin_batch()

    def realtime_deadline_ns(self) -> int:
        """Real time: monotonic time [ns] of the physics step at which the next stream falls due.

        Deadlines are whole physics steps from the anchor (integer nanoseconds): no drift.
        """
        dt = self.rt_dt_us
        due = self.streams.next_due_after(self.t_us)
        k = max(1, -(-(due - self.t_us) // dt))
        return self._anchor_ns + (self.t_us + k * dt - self._anchor_us) * 1000

    def advance_realtime(self, wall_now_ns: int) -> None:
        """Real time (or free run): physics up to the wall clock, then the streams due, sent at once.

        Streams are checked once per call, at the newest physics step, so one call never
        sends two periods' state groups: a group that is :data:`RT_MAX_BEHIND_PERIODS`
        periods or more behind is skipped (its physics still runs) and counted as an overrun.
        """
        dt_us = self.rt_dt_us
        target = self._anchor_us + (wall_now_ns - self._anchor_ns) // 1000
        steps = (target - self.t_us) // dt_us
        if steps <= 0:
            return
        if steps > _MAX_CATCHUP_STEPS:  # stalled (debugger, overload): slow sim time down, no burst
            steps = _MAX_CATCHUP_STEPS
            self._anchor_us = self.t_us + steps * dt_us
            self._anchor_ns = wall_now_ns
            self.stats.realtime_stalls += 1
        t_first_us = self.t_us + dt_us
        dt_s = dt_us * 1e-6
        left = steps
        while left > 0:
            if self.t_us >= self._next_ctrl_us:
                self._update_behaviour()
                self._control_tick()
                self._next_ctrl_us = self.t_us + self.control_period_us
            # Steps up to the next control tick share one held command (one _physics call).
            n = min(left, max(1, -(-(self._next_ctrl_us - self.t_us) // dt_us)))
            self._physics(n, dt_s, self.t_us * 1e-6)
            self.t_us += n * dt_us
            left -= n
        self._update_behaviour()
        self._send_realtime_streams(t_first_us, wall_now_ns)

    def _send_realtime_streams(self, t_first_us: int, wall_now_ns: int) -> None:
        """The streams due at :attr:`t_us` (one datagram, flushed now), on their interval grids.

        ``t_first_us``: the first physics step of this advance (a stream due before it could
        not have gone out earlier, e.g. just set by SET_MESSAGE_INTERVAL).
        """
        sched = self.streams
        nd = sched.next_due_us
        now_us = self.t_us
        att_iv = sched.interval_us(MSG_ATTITUDE) or 0
        if att_iv > 0:
            att_due = max(nd[MSG_ATTITUDE], t_first_us)
            if now_us >= att_due:
                late_us = (wall_now_ns - self._anchor_ns) // 1000 + self._anchor_us - att_due
                if late_us > self.stats.realtime_late_max_us:
                    self.stats.realtime_late_max_us = late_us
                behind = (now_us - att_due) // att_iv
                if behind >= RT_MAX_BEHIND_PERIODS:
                    self.stats.realtime_overruns += 1
                    self.stats.realtime_skipped_groups += behind
        due = sched.due(now_us)
        if not due:
            return
        for mid in due:  # next time on the interval's grid (same-interval streams stay together)
            iv = sched.intervals_us[mid]
            nd[mid] = (now_us // iv + 1) * iv
        self.send_streams(due)
        if self.endpoint._batch is not None:  # this period's group goes out on its own, now
            self.endpoint.flush()
            self.endpoint.begin_batch()

    # ================================================================ receiving
    def _for_us(self, target_system: int, target_component: int | None = None) -> bool:
        if target_system not in (0, SYSTEM_ID):
            self.counters.wrong_target += 1
            return False
        if target_component is not None and target_component not in (0, COMPONENT_ID):
            self.counters.wrong_target += 1
            return False
        return True

    def handle(self, msg: object) -> None:
        """Dispatch one received message."""
        h = self._handlers.get(msg.msgid)  # type: ignore[attr-defined]
        if h is None:
            self.counters.unhandled += 1
            return
        try:
            h(msg)
        except Exception:  # one packet never ends the vehicle: counted, the first one logged
            c = self.counters
            c.handler_errors += 1
            if c.handler_errors == 1:
                sys.stderr.write(
                    f"sim-vehicle: error handling {msg.msgname} (dropped; further ones counted):\n"
                    + traceback.format_exc()
                )
                sys.stderr.flush()

    def _setpoint_received(self, sp: Setpoint | None) -> None:
        """Common tail of both setpoint messages (addressed to us)."""
        t_s = self.t_us * 1e-6
        if sp is not None:
            self.setpoint = sp
            self.modes.note_setpoint(t_s)
            self.stats.setpoints_applied += 1
            if self._behaviour is Behaviour.SETPOINT and not self.options.lockstep:
                self._control_tick()
        if self.options.lockstep:
            self._last_setpoint_wall = time.monotonic()
            if self._free_running:
                self._free_running = False
            self._lockstep_started = True
            if self._link is not None:
                # Behind a lossy link the barrier is the run loop's (_link_lockstep_tick);
                # the setpoint applies from the physics step it arrives in.
                self._link_rebase(True)
                if sp is not None and self._behaviour is Behaviour.SETPOINT:
                    self._control_tick()
                return
            self.advance_period()

    def _clamp(self, v: float, lo: float, hi: float) -> float:
        if v < lo:
            self.counters.clamped += 1
            return lo
        if v > hi:
            self.counters.clamped += 1
            return hi
        return v

    def _on_actuator_target(self, m: object) -> None:
        """SET_ACTUATOR_CONTROL_TARGET group 0: normalized torque and throttle.

        Acts only where :attr:`actuator_path` (the bundled identity, or PX4 <= 1.13). PX4 >= 1.14
        and ArduCopter have no handler for it: the frame is accepted and ignored (no ACK, no
        effect, no proof of life), counted in ``actuator_targets_ignored``.
        """
        if not self._for_us(m.target_system, m.target_component):  # type: ignore[attr-defined]
            return
        sp = None
        c = m.controls  # type: ignore[attr-defined]
        if not self.actuator_path:
            self.stats.actuator_targets_ignored += 1
        elif m.group_mlx != 0:  # type: ignore[attr-defined]
            self.stats.invalid_setpoints += 1
        elif not (
            math.isfinite(c[0]) and math.isfinite(c[1]) and math.isfinite(c[2]) and math.isfinite(c[3])
        ):
            self.counters.non_finite_refused += 1
        else:
            cl = self._clamp
            before = self.counters.clamped
            tn = (cl(c[0], -1.0, 1.0), cl(c[1], -1.0, 1.0), cl(c[2], -1.0, 1.0))
            th = cl(c[3], 0.0, 1.0)
            if self.counters.clamped != before:
                self.counters.clamped = before + 1  # one clamped setpoint, however many fields
            sp = Setpoint(SetpointKind.ACTUATOR, th, torque_norm=tn)
        self._setpoint_received(sp)

    def _on_attitude_target(self, m: object) -> None:
        """SET_ATTITUDE_TARGET as the impersonated autopilot takes it.

        PX4 (``mavlink_receiver.cpp`` ``handle_message_set_attitude_target``, with PR #27627):
        attitude enabled -> attitude setpoint; else roll and pitch rates both set -> rate
        setpoint (an ignored yaw rate flies 0 here). THROTTLE_IGNORE without THRUST_BODY_SET,
        a zero or non-finite quaternion with the attitude enabled, or rates without roll and
        pitch: the message is ignored whole (no setpoint, no proof of life). A finite non-unit
        quaternion is normalized. ``thrust`` is normalized thrust [0, 1].

        ArduCopter (``GCS_Mavlink.cpp`` ``handle_message_set_attitude_target``): ignored outside
        GUIDED / GUIDED_NOGPS; THROTTLE_IGNORE, a quaternion off unit length by more than 1e-3,
        or a partial rate mask re-initialise guided mode (the setpoint is dropped: GUIDED holds
        position, GUIDED_NOGPS levels and holds altitude). ``thrust`` is a climb rate (0.5
        holds altitude; above, up to WPNAV_SPEED_UP; below, down to WPNAV_SPEED_DN) unless
        GUID_OPTIONS bit 3 makes it normalized thrust.

        Non-finite rates or thrust are refused (counted, the previous setpoint held) by both.
        """
        if not self._for_us(m.target_system, m.target_component):  # type: ignore[attr-defined]
            return
        mask = int(m.type_mask)  # type: ignore[attr-defined]
        rates = (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate)  # type: ignore[attr-defined]
        q = tuple(m.q)  # type: ignore[attr-defined]
        rate_bits = mask & _RATES_IGNORE
        use_att = not (mask & _ATT_IGNORE)
        before = self.counters.clamped
        if self.profile is Profile.PX4:
            sp = self._px4_attitude_target(m, mask, rates, q, rate_bits, use_att)
        else:
            sp = self._ap_attitude_target(m, mask, rates, q, rate_bits, use_att)
        if sp is _IGNORED:
            self.stats.ignored_setpoints += 1
            sp = None
        if self.counters.clamped > before + 1:
            self.counters.clamped = before + 1
        self._setpoint_received(sp)  # type: ignore[arg-type]

    def _rates_setpoint(self, rates: tuple[float, float, float], rate_bits: int) -> Vec3:
        lim = RATE_SETPOINT_MAX_RADPS
        return tuple(  # type: ignore[return-value]
            0.0 if rate_bits & (1 << k) else self._clamp(rates[k], -lim, lim) for k in range(3)
        )

    def _px4_attitude_target(self, m, mask, rates, q, rate_bits, use_att):  # type: ignore[no-untyped-def]
        thrust_body = bool(mask & _THRUST_BODY_SET)
        throttle_ignore = bool(mask & _THRUST_IGNORE)
        if throttle_ignore and not thrust_body:
            return _IGNORED  # no thrust source: no proof of life (PX4 PR #27627)
        if thrust_body and (use_att or throttle_ignore):
            # thrust_body[3] is a MAVLink 2 extension pymavlink 2.4.x's dialects do not
            # define: such a setpoint cannot be read, so it is dropped.
            tb = getattr(m, "thrust_body", None)
            if tb is None:
                return _IGNORED
            thrust = -float(tb[2])
        else:
            thrust = float(m.thrust)  # PX4's rate branch takes the scalar thrust
        if use_att:
            if not all(math.isfinite(v) for v in q):
                self.counters.non_finite_refused += 1
                return _IGNORED
            n = math.sqrt(sum(v * v for v in q))
            if n == 0.0:
                return _IGNORED
            if not math.isfinite(thrust):
                self.counters.non_finite_refused += 1
                return None
            qn = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
            return Setpoint(SetpointKind.ATTITUDE, self._clamp(thrust, 0.0, 1.0), quat_frd_to_ned=qn)
        if rate_bits & 3:
            self.stats.invalid_setpoints += 1
            return _IGNORED  # neither attitude nor roll+pitch rates: PX4 publishes nothing
        if not all(math.isfinite(v) for v in (*rates, thrust)):
            self.counters.non_finite_refused += 1
            return None
        r = self._rates_setpoint(rates, rate_bits)
        return Setpoint(SetpointKind.RATES, self._clamp(thrust, 0.0, 1.0), rates_frd_radps=r)

    def _ap_attitude_target(self, m, mask, rates, q, rate_bits, use_att):  # type: ignore[no-untyped-def]
        if not self.modes.mode.accepts_setpoints:
            return _IGNORED
        thrust = float(m.thrust)
        invalid = bool(mask & _THRUST_IGNORE) or rate_bits not in (0, _RATES_IGNORE)
        if use_att and not invalid:
            if not all(math.isfinite(v) for v in q):
                self.counters.non_finite_refused += 1
                invalid = True
            elif abs(math.sqrt(sum(v * v for v in q)) - 1.0) > 1e-3:
                invalid = True  # Quaternion::is_unit_length
        if invalid:
            self.stats.invalid_setpoints += 1
            self.setpoint = None
            self.modes.guided_reinit()
            return None
        if not all(math.isfinite(v) for v in (*rates, thrust)):
            self.counters.non_finite_refused += 1
            return None
        climb = None
        if int(self.params.get("GUID_OPTIONS")) & GUID_OPTIONS_THRUST:
            th = self._clamp(thrust, 0.0, 1.0)  # ArduCopter clips to [-1, 1]; rotors cannot reverse
        else:
            t = self._clamp(thrust, 0.0, 1.0)
            if t >= 0.5:
                climb = (t - 0.5) * 2.0 * self.params.get("WPNAV_SPEED_UP") * 0.01
            else:
                climb = -(0.5 - t) * 2.0 * self.params.get("WPNAV_SPEED_DN") * 0.01
            th = self.config.hover_throttle
        if use_att:
            n = math.sqrt(sum(v * v for v in q))
            qn = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
            return Setpoint(SetpointKind.ATTITUDE, th, quat_frd_to_ned=qn, climb_rate_mps=climb)
        r = self._rates_setpoint(rates, rate_bits)
        return Setpoint(SetpointKind.RATES, th, rates_frd_radps=r, climb_rate_mps=climb)

    # commands ---------------------------------------------------------------
    def _on_command(self, m: object) -> None:
        if not self._for_us(m.target_system, m.target_component):  # type: ignore[attr-defined]
            return
        args = CommandArgs.from_message(m)
        self.stats.commands += 1
        res = self._router.handle(args)
        if res.result == M.MAV_RESULT_UNSUPPORTED:
            self.stats.commands_unsupported += 1
        self.endpoint.send(CommandRouter.ack(args, res.result))
        if res.reason and res.result != M.MAV_RESULT_ACCEPTED:
            self._event(res.reason, M.MAV_SEVERITY_WARNING)
        for f in res.followups:
            if f == "state_group":
                self.send_state_group()
            elif isinstance(f, int):
                self.send_streams([f])
            else:
                self.endpoint.send(f)  # type: ignore[arg-type]
        self._update_behaviour_passive()

    def _update_behaviour_passive(self) -> None:
        """After a command: re-evaluate the behaviour without advancing time."""
        t_s = self.t_us * 1e-6
        b = self.modes.behaviour(t_s)
        if b is not self._behaviour or self.modes.epoch != self._epoch:
            self._enter(b)
        self._flush_mode_events()

    def _make_router(self) -> CommandRouter:
        r = CommandRouter()
        r.register(M.MAV_CMD_COMPONENT_ARM_DISARM, self._cmd_arm)
        r.register(M.MAV_CMD_DO_SET_MODE, self._cmd_set_mode)
        r.register(M.MAV_CMD_NAV_TAKEOFF, self._cmd_takeoff)
        r.register(M.MAV_CMD_NAV_LAND, self._cmd_land)
        r.register(M.MAV_CMD_SET_MESSAGE_INTERVAL, self._cmd_set_interval)
        r.register(M.MAV_CMD_GET_MESSAGE_INTERVAL, self._cmd_get_interval)
        r.register(M.MAV_CMD_REQUEST_MESSAGE, self._cmd_request_message)
        r.register(
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
            lambda a: CommandResult(M.MAV_RESULT_ACCEPTED, followups=(self.autopilot_version(),)),
        )
        return r

    def _nonfinite(self, name: str) -> CommandResult:
        self.counters.non_finite_refused += 1
        return CommandResult(M.MAV_RESULT_DENIED, f"{name}: non-finite parameter")

    def _cmd_arm(self, a: CommandArgs) -> CommandResult:
        if not math.isfinite(a.params[0]):
            return self._nonfinite("ARM_DISARM")
        force = a.params[1] == FORCE_MAGIC
        ans = self.modes.request_arm(a.params[0], force, self.plant.on_ground, self.t_us * 1e-6)
        return CommandResult(ans.result, ans.reason)

    def _cmd_set_mode(self, a: CommandArgs) -> CommandResult:
        if not all(math.isfinite(v) for v in a.params[:3]):
            return self._nonfinite("DO_SET_MODE")
        base = int(a.params[0])
        if not base & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return CommandResult(
                M.MAV_RESULT_UNSUPPORTED, "DO_SET_MODE needs MAV_MODE_FLAG_CUSTOM_MODE_ENABLED"
            )
        if self.profile is Profile.PX4:
            main, sub = int(a.params[1]), int(a.params[2])
            if not (0 <= main <= 255 and 0 <= sub <= 255):
                return CommandResult(M.MAV_RESULT_DENIED, "mode out of range")
            custom = (main << 16) | (sub << 24)
        else:
            got = _wire_int(a.params[1], 0, _UINT32_MAX)
            if got is None:
                return CommandResult(M.MAV_RESULT_DENIED, "mode out of range")
            custom = got
        ans = self.modes.request_mode(custom, self.t_us * 1e-6)
        return CommandResult(ans.result, ans.reason)

    def _on_set_mode(self, m: object) -> None:
        if not self._for_us(m.target_system):  # type: ignore[attr-defined]
            return
        cmd = M.MAV_CMD_DO_SET_MODE if self.profile is Profile.PX4 else M.MAVLINK_MSG_ID_SET_MODE
        if not m.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:  # type: ignore[attr-defined]
            result, reason = M.MAV_RESULT_UNSUPPORTED, "SET_MODE needs MAV_MODE_FLAG_CUSTOM_MODE_ENABLED"
        else:
            ans = self.modes.request_mode(int(m.custom_mode), self.t_us * 1e-6)  # type: ignore[attr-defined]
            result, reason = ans.result, ans.reason
        self.endpoint.send(M.MAVLink_command_ack_message(cmd, result, 0, 0, m.sysid, m.compid))
        if reason and result != M.MAV_RESULT_ACCEPTED:
            self._event(reason, M.MAV_SEVERITY_WARNING)
        self._update_behaviour_passive()

    def _cmd_takeoff(self, a: CommandArgs) -> CommandResult:
        """NAV_TAKEOFF. PX4 (navigator ``takeoff.cpp`` ``set_takeoff_position``): param7 is the
        altitude AMSL; NaN means MIS_TAKEOFF_ALT; the goal is at least MIS_TAKEOFF_ALT above
        the current altitude ("Using minimum takeoff altitude"). ArduPilot: param7 is the
        altitude above home, MIS_TAKEOFF_ALT when not positive. Capped at 100 m here."""
        alt_param = a.params[6]
        min_alt = self.params.get("MIS_TAKEOFF_ALT")
        if self.profile is Profile.PX4:
            here_m = -self.plant.measured().position_ned_m[2]  # above home
            floor = here_m + min_alt
            rel = alt_param - HOME_ALT_AMSL_M if math.isfinite(alt_param) else floor
            if rel < floor:
                if rel < floor - 0.1:
                    self._event(f"Using minimum takeoff altitude: {min_alt:.2f} m", M.MAV_SEVERITY_WARNING)
                rel = floor
        else:
            rel = alt_param if math.isfinite(alt_param) and alt_param > 0.0 else min_alt
        ans = self.modes.request_takeoff()
        if ans.accepted:
            self._takeoff_alt_m = min(rel, 100.0)
        return CommandResult(ans.result, ans.reason)

    def _cmd_land(self, _a: CommandArgs) -> CommandResult:
        ans = self.modes.request_land()
        return CommandResult(ans.result, ans.reason)

    def _cmd_set_interval(self, a: CommandArgs) -> CommandResult:
        mid_f, iv_f = a.params[0], a.params[1]
        if not (math.isfinite(mid_f) and math.isfinite(iv_f)):
            return self._nonfinite("SET_MESSAGE_INTERVAL")
        mid_or_none = _wire_int(mid_f, 0, _MSG_ID_INTERVAL_MAX)
        iv_or_none = _wire_int(iv_f, -1, _INT32_MAX)
        if mid_or_none is None or iv_or_none is None:
            # MESSAGE_INTERVAL reports the interval as int32 [us] and the id as uint16:
            # anything it could not carry back is refused (PX4: MAV_RESULT_FAILED for an
            # interval it cannot configure).
            return CommandResult(
                M.MAV_RESULT_DENIED,
                f"SET_MESSAGE_INTERVAL: message {mid_f:g} / interval {iv_f:g} us out of range",
            )
        mid, iv = mid_or_none, iv_or_none
        if mid == MSG_HEARTBEAT:
            if iv == 0:
                iv = HEARTBEAT_INTERVAL_US
            if iv < 0 or iv < 100_000:
                return CommandResult(M.MAV_RESULT_DENIED, "HEARTBEAT interval must be >= 100 ms")
            self.heartbeat_interval_us = iv
            return CommandResult(M.MAV_RESULT_ACCEPTED)
        if self.streams.interval_us(mid) is None:
            return CommandResult(M.MAV_RESULT_UNSUPPORTED, f"no stream for message {mid}")
        if iv < -1 or 0 < iv < MIN_INTERVAL_US:
            return CommandResult(
                M.MAV_RESULT_DENIED, f"interval {iv} us: must be -1, 0 or >= {MIN_INTERVAL_US}"
            )
        if mid == MSG_ATTITUDE and self.options.lockstep:
            if iv == -1:
                return CommandResult(M.MAV_RESULT_DENIED, "lockstep: ATTITUDE is the control period")
            self.streams.set_interval_us(mid, iv, self.t_us)
            self.params.set_internal("SIM_CTRL_RATE", self._ctrl_rate_hz())
            return CommandResult(M.MAV_RESULT_ACCEPTED)
        self.streams.set_interval_us(mid, iv, self.t_us)
        return CommandResult(M.MAV_RESULT_ACCEPTED)

    def _cmd_get_interval(self, a: CommandArgs) -> CommandResult:
        if not math.isfinite(a.params[0]):
            return self._nonfinite("GET_MESSAGE_INTERVAL")
        mid = _wire_int(a.params[0], 0, _MSG_ID_INTERVAL_MAX)
        if mid is None:
            # PX4 casts param1 to int and answers MESSAGE_INTERVAL(uint16 id) regardless
            # (mavlink_receiver.cpp get_message_interval); an id that MESSAGE_INTERVAL cannot
            # carry is refused here instead of truncated.
            return CommandResult(
                M.MAV_RESULT_DENIED, f"GET_MESSAGE_INTERVAL: message id {a.params[0]:g} out of range"
            )
        if mid == MSG_HEARTBEAT:
            iv = self.heartbeat_interval_us
        else:
            got = self.streams.interval_us(mid)
            iv = 0 if got is None else got
        return CommandResult(M.MAV_RESULT_ACCEPTED, followups=(M.MAVLink_message_interval_message(mid, iv),))

    def _cmd_request_message(self, a: CommandArgs) -> CommandResult:
        if not math.isfinite(a.params[0]):
            return self._nonfinite("REQUEST_MESSAGE")
        mid_or_none = _wire_int(a.params[0], 0, _MSG_ID_MAX)
        if mid_or_none is None:
            return CommandResult(
                M.MAV_RESULT_DENIED, f"REQUEST_MESSAGE: message id {a.params[0]:g} out of range"
            )
        mid = mid_or_none
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return CommandResult(M.MAV_RESULT_ACCEPTED, followups=(self.autopilot_version(),))
        if mid == MSG_HEARTBEAT:
            m = self.modes
            hb = M.MAVLink_heartbeat_message(
                M.MAV_TYPE_QUADROTOR, m.autopilot, m.base_mode, m.custom_mode, m.system_status, 3
            )
            return CommandResult(M.MAV_RESULT_ACCEPTED, followups=(hb,))
        if mid == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            return self._cmd_get_interval(
                CommandArgs(
                    M.MAV_CMD_GET_MESSAGE_INTERVAL,
                    (a.params[1], 0, 0, 0, 0, 0, 0),
                    a.source_system,
                    a.source_component,
                )
            )
        if mid == MSG_ATTITUDE and self.options.lockstep:
            return CommandResult(M.MAV_RESULT_ACCEPTED, followups=("state_group",))  # type: ignore[arg-type]
        if mid in BUILDERS:
            return CommandResult(M.MAV_RESULT_ACCEPTED, followups=(mid,))  # type: ignore[arg-type]
        return CommandResult(M.MAV_RESULT_UNSUPPORTED, f"cannot send message {mid}")

    # params -----------------------------------------------------------------
    def _on_param_request_list(self, m: object) -> None:
        """PX4's pacing (mavlink_parameters.cpp): a request (re)starts one cursor over the
        list; the loop sends at most :data:`PARAM_LIST_BURST` values per pass
        (:meth:`_pump_param_list`), so requests restart the list instead of multiplying it."""
        if not self._for_us(m.target_system, m.target_component):  # type: ignore[attr-defined]
            return
        self._param_list_index = 0
        self.stats.param_list_requests += 1

    def _pump_param_list(self, now_s: float) -> None:
        """Send the next burst of a requested parameter list (at most one burst per
        :data:`PARAM_LIST_PASS_S` of wall clock)."""
        idx = self._param_list_index
        if idx < 0 or now_s < self._param_list_next_s:
            return
        self._param_list_next_s = now_s + PARAM_LIST_PASS_S
        names = self.params.names()
        end = min(len(names), idx + PARAM_LIST_BURST)
        for name in names[idx:end]:
            self.endpoint.send(self.params.value_message(name))
        self._param_list_index = end if end < len(names) else -1

    def _on_param_request_read(self, m: object) -> None:
        if not self._for_us(m.target_system, m.target_component):  # type: ignore[attr-defined]
            return
        idx = int(m.param_index)  # type: ignore[attr-defined]
        name = self.params.name_at(idx) if idx >= 0 else str(m.param_id)  # type: ignore[attr-defined]
        if name is None or name not in self.params:
            self.stats.params_unknown += 1
            self._event(f"unknown parameter {m.param_id if idx < 0 else idx}", M.MAV_SEVERITY_WARNING)  # type: ignore[attr-defined]
            return
        self.endpoint.send(self.params.value_message(name))

    def _on_param_set(self, m: object) -> None:
        if not self._for_us(m.target_system, m.target_component):  # type: ignore[attr-defined]
            return
        name = str(m.param_id)  # type: ignore[attr-defined]
        if name not in self.params:
            self.stats.params_unknown += 1
            self._event(f"unknown parameter {name}", M.MAV_SEVERITY_WARNING)
            return
        ptype = int(m.param_type)  # type: ignore[attr-defined]
        value = self.params.decode(name, float(m.param_value), ptype)  # type: ignore[attr-defined]
        res = self.params.set(name, value, ptype)
        if not res.accepted:
            self.stats.params_refused += 1
            if not math.isfinite(value):
                self.counters.non_finite_refused += 1
            self._event(f"param refused: {res.reason}", M.MAV_SEVERITY_WARNING)
        self.endpoint.send(self.params.value_message(name))

    def _on_mission_request_list(self, m: object) -> None:
        """No mission storage: every mission type is empty (ground stations ask on connect)."""
        if not self._for_us(m.target_system, m.target_component):  # type: ignore[attr-defined]
            return
        self.endpoint.send(
            M.MAVLink_mission_count_message(m.sysid, m.compid, 0, m.mission_type)  # type: ignore[attr-defined]
        )

    def autopilot_version(self) -> object:
        """AUTOPILOT_VERSION: the firmware version acted as, the identity's ids."""
        return autopilot_version(
            self.firmware,
            bundled=self.options.bundled_identity,
            actuator_target=self.actuator_path,
            bytewise=self.profile is Profile.PX4,
        )

    def _on_ping(self, m: object) -> None:
        """PING as PX4's ``handle_message_ping``: a request (target 0/0) goes back to its sender
        with the same time_usec and seq; a PING addressed to us is a reply (nothing to send)."""
        if m.target_system != 0 or m.target_component != 0:  # type: ignore[attr-defined]
            return
        self.endpoint.send(
            M.MAVLink_ping_message(m.time_usec, m.seq, m.sysid, m.compid)  # type: ignore[attr-defined]
        )
        self.stats.pings_answered += 1

    def _on_timesync(self, m: object) -> None:
        reply = timesync_reply(m, self.t_us * 1000)
        if reply is not None:
            self.endpoint.send(reply)

    # ================================================================ main loop
    def _check_state(self) -> None:
        st = self.plant.state()
        if not st.is_finite():
            self.stats.state_finite = False

    def _wait_realtime(self, limit_s: float) -> bool:
        """Real time: sleep until the next stream deadline (or ``limit_s``, or a message).

        ``select`` sleeps until :data:`RT_SPIN_MARGIN_NS` before the deadline, then the
        remaining time is spun on the monotonic clock, so the period's streams leave within
        microseconds of their deadline. True: go and read the socket (a message may wait).
        """
        tr = self.endpoint.transport
        now_ns = time.monotonic_ns()
        deadline_ns = self.realtime_deadline_ns()
        limit_ns = now_ns + int(limit_s * 1e9)
        if limit_ns < deadline_ns:  # nothing due before the heartbeat / the 50 ms cap
            return tr.wait(limit_s)
        sleep_ns = deadline_ns - RT_SPIN_MARGIN_NS - now_ns
        if sleep_ns > 0 and tr.wait(sleep_ns * 1e-9):
            return True  # a message first (a setpoint applies from the step it arrives in)
        clock = time.monotonic_ns
        while clock() < deadline_ns:
            pass
        return True

    def run(self, should_stop: Callable[[], bool] | None = None) -> None:
        """Serve until ``should_stop()`` is true or :attr:`stop_requested` is set."""
        ep = self.endpoint
        tr = ep.transport
        lockstep = self.options.lockstep
        set_timer_slack_ns(1000)
        prio = self.options.realtime_priority
        if not lockstep and prio > 0 and set_fifo_priority(prio):
            self.stats.realtime_priority = prio
        gc.collect()
        gc.freeze()  # set-up objects (pymavlink's dialect, ...) out of the collector: short pauses
        wall0 = time.monotonic()
        self._anchor_ns = time.monotonic_ns()
        self._anchor_us = self.t_us
        next_hb = wall0
        self._load_window_start = wall0
        link = self._link
        while not self.stop_requested and not (should_stop is not None and should_stop()):
            ep.flush()
            if link is not None:
                link.release()
            ep.begin_batch()
            now = time.monotonic()
            if self._param_list_index >= 0:
                self._pump_param_list(now)
            if now >= next_hb:
                self.send_heartbeat()
                next_hb += self.heartbeat_interval_us * 1e-6
                if next_hb < now:
                    next_hb = now + self.heartbeat_interval_us * 1e-6
            if lockstep and not self._free_running:
                timeout = next_hb - now
                if self._lockstep_started:
                    timeout = min(timeout, self._last_setpoint_wall + self.options.lockstep_timeout_s - now)
                if link is not None and self._lockstep_started and not self._link_waiting:
                    timeout = 0.0  # the client has nothing to answer: run on
                if self._param_list_index >= 0:
                    timeout = min(timeout, PARAM_LIST_PASS_S)
                readable = tr.wait(max(0.0, min(timeout, 0.05)))
            else:
                cap = PARAM_LIST_PASS_S if self._param_list_index >= 0 else 0.05
                readable = self._wait_realtime(max(0.0, min(next_hb - now, cap)))
            t_busy = time.monotonic()
            if self._free_running:
                self.advance_realtime(time.monotonic_ns())
            if readable or link is not None:
                if link is not None:
                    # Lockstep: the client's answer left when its state group reached it.
                    link.up_sent_us = link.newest_state_due_us if self._link_on_vehicle_time else None
                msgs = ep.receive()
                if link is not None and link.take_response() and lockstep:
                    self._link_waiting = False
                    self._link_grace = True
                    self._last_setpoint_wall = time.monotonic()
                if lockstep and tr.peer_generation != self._peer_generation:
                    self._peer_generation = tr.peer_generation
                    self.send_state_group()
                for m in msgs:
                    self.handle(m)
            if (
                link is not None
                and lockstep
                and self._lockstep_started
                and not self._free_running
                and not self._link_waiting
            ):
                self._link_lockstep_tick()
            if lockstep and not self._free_running and self._lockstep_started and (
                link is None or self._link_waiting
            ):
                now2 = time.monotonic()
                if now2 - self._last_setpoint_wall > self.options.lockstep_timeout_s:
                    self._free_running = True
                    self._link_rebase(False)
                    self.stats.free_run_episodes += 1
                    self._anchor_ns = time.monotonic_ns()
                    self._anchor_us = self.t_us
                    self._event("lockstep: client silent, free-running in real time", M.MAV_SEVERITY_WARNING)
            end = time.monotonic()
            self._busy_s += end - t_busy
            if end - self._load_window_start >= 1.0:
                self._load_permille = int(1000 * self._busy_s / (end - self._load_window_start))
                self._busy_s = 0.0
                self._load_window_start = end
                if self.stats.realtime_priority and self._load_permille > RT_PRIORITY_MAX_LOAD_PERMILLE:
                    set_fifo_priority(0)
                    self.stats.realtime_priority = 0
                    self._event(
                        f"real time: loop busy {self._load_permille / 10:.0f}% of a second: "
                        "back to normal scheduling",
                        M.MAV_SEVERITY_WARNING,
                    )
        ep.flush()
        gc.unfreeze()
        if self.stats.realtime_priority:
            set_fifo_priority(0)
        self.stats.wall_time_s = time.monotonic() - wall0
        self._check_state()

    def finish(self, stats_path: Path | None = None) -> VehicleStats:
        """Fill the stats, send the counters STATUSTEXT, write ``stats_path`` (JSON)."""
        st = self.stats
        st.sim_time_s = self.t_us * 1e-6
        st.plant_nonfinite_commands = self.plant.nonfinite_commands
        st.plant_nonfinite_state_resets = self.plant.nonfinite_state_resets
        st.plant_rate_clamps = self.plant.rate_clamps
        st.link.send_errors = getattr(self.endpoint.transport, "send_errors", 0)
        st.link.foreign_senders = getattr(self.endpoint.transport, "foreign_senders", 0)
        if self._link is not None:
            st.link_impairment = self._link.counters_dict()
        self._check_state()
        c = st.link
        summary = (
            f"sim-vehicle: malformed {c.malformed + c.truncated} crc {c.bad_crc} unknown {c.unknown} "
            f"nonfinite {c.non_finite_refused} clamped {c.clamped} target {c.wrong_target} "
            f"unsigned {c.unsigned_refused + c.bad_signature_refused}"
        )
        for k in range(0, len(summary), 50):
            self.endpoint.send(statustext(M.MAV_SEVERITY_INFO, summary[k : k + 50]))
        if stats_path is not None:
            stats_path.write_text(json.dumps(st.as_dict(), indent=2, sort_keys=True) + "\n")
        return st


__all__ = [
    "PROTECTED_IDS",
    "ServerOptions",
    "Setpoint",
    "SetpointKind",
    "VehicleServer",
    "VehicleStats",
    "f32",
]
