"""Typed data that crosses module boundaries: vehicle state, reference sample, command.

All quantities are SI and carry their frame in the field name:

* ``ned``: world frame, x north, y east, z down (MAVLink LOCAL_POSITION_NED).
* ``frd``: body frame, x forward, y right, z down (MAVLink ATTITUDE rates).
* Euler angles are the Z-Y-X (yaw, pitch, roll) angles of the FRD body relative to
  NED, exactly as MAVLink ATTITUDE carries them.

Vectors are plain ``tuple[float, float, float]``: immutable, cheap to build and to
index in the 250 Hz-1 kHz control loop (numpy scalars are an order of magnitude
slower to index there).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

Vec3 = tuple[float, float, float]
Vec2 = tuple[float, float]

ZERO3: Vec3 = (0.0, 0.0, 0.0)


def vec3(values: object) -> Vec3:
    """Coerce any 3-sequence (list, numpy array, tuple) to a ``Vec3`` of floats."""
    a, b, c = values  # type: ignore[misc]
    return (float(a), float(b), float(c))


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Full rigid-body state as MAVLink reports it.

    Attributes:
        time_s: vehicle time [s] (time_boot_ms / 1000 for a MAVLink vehicle).
        position_ned_m: position of the centre of mass in NED [m].
        velocity_ned_mps: velocity in NED [m/s].
        euler_rad: Z-Y-X Euler angles (roll, pitch, yaw) of FRD relative to NED [rad].
        rates_frd_radps: body angular rates (p, q, r) in FRD [rad/s].
    """

    time_s: float
    position_ned_m: Vec3
    velocity_ned_mps: Vec3
    euler_rad: Vec3
    rates_frd_radps: Vec3

    def is_finite(self) -> bool:
        """True when every number in the state is finite."""
        isf = math.isfinite
        return (
            isf(self.time_s)
            and all(isf(v) for v in self.position_ned_m)
            and all(isf(v) for v in self.velocity_ned_mps)
            and all(isf(v) for v in self.euler_rad)
            and all(isf(v) for v in self.rates_frd_radps)
        )


@dataclass(frozen=True, slots=True)
class ReferenceSample:
    """One sample of a reference trajectory with its analytic derivatives.

    Attributes:
        time_s: reference time [s].
        position_ned_m, velocity_ned_mps, acceleration_ned_mps2, jerk_ned_mps3,
        snap_ned_mps4: position and its derivatives 1-4 in NED [m, m/s, ..., m/s^4].
        yaw_rad, yaw_rate_radps, yaw_accel_radps2: Z-Y-X yaw of FRD relative to NED and
            its derivatives 1-2 [rad, rad/s, rad/s^2]. Yaw is continuous (not wrapped).
    """

    time_s: float
    position_ned_m: Vec3
    velocity_ned_mps: Vec3 = ZERO3
    acceleration_ned_mps2: Vec3 = ZERO3
    jerk_ned_mps3: Vec3 = ZERO3
    snap_ned_mps4: Vec3 = ZERO3
    yaw_rad: float = 0.0
    yaw_rate_radps: float = 0.0
    yaw_accel_radps2: float = 0.0


class Limit(enum.IntFlag):
    """Which limits or guards shaped a command (bit set)."""

    NONE = 0
    THRUST_LOW = enum.auto()
    THRUST_HIGH = enum.auto()
    TORQUE_X = enum.auto()
    TORQUE_Y = enum.auto()
    TORQUE_Z = enum.auto()
    #: Roll or pitch too close to +-90 deg: the UC-FAS model is singular there.
    GUARD_ATTITUDE = enum.auto()
    #: u0 <= 0 (no upward thrust to steer with): G_X is singular.
    GUARD_U0 = enum.auto()
    #: A non-finite number in the state, the reference or an intermediate result.
    GUARD_NONFINITE = enum.auto()

    @property
    def saturated(self) -> bool:
        """True when an actuator limit (thrust or torque) clipped the command."""
        return bool(self & SATURATION_MASK)

    @property
    def fallback(self) -> bool:
        """True when a domain guard replaced the control law by the fallback command."""
        return bool(self & GUARD_MASK)


#: The actuator-limit bits of :class:`Limit` as an int, for masks over arrays and hot loops.
SATURATION_MASK = int(Limit.THRUST_LOW | Limit.THRUST_HIGH | Limit.TORQUE_X | Limit.TORQUE_Y | Limit.TORQUE_Z)
#: The domain-guard (fallback) bits of :class:`Limit` as an int.
GUARD_MASK = int(Limit.GUARD_ATTITUDE | Limit.GUARD_U0 | Limit.GUARD_NONFINITE)


@dataclass(frozen=True, slots=True)
class Command:
    """Thrust/torque command for the vehicle.

    Attributes:
        thrust_n: collective thrust along body -z (up for a level vehicle) [N], >= 0
            for a physical vehicle.
        torque_frd_nm: body torques about FRD x, y, z [N m].
    """

    thrust_n: float
    torque_frd_nm: Vec3


@dataclass(frozen=True, slots=True)
class ControlOutput:
    """What a controller returns for one (state, reference) pair.

    Attributes:
        command: the saturated, finite command to send.
        limits: which limits or guards shaped it.
        diagnostics: controller-specific internals (for UC-FAS a
            :class:`ucfas_mav.control.ucfas.UCFASDiagnostics`), or None.
    """

    command: Command
    limits: Limit = Limit.NONE
    diagnostics: object | None = field(default=None)


_new_object = object.__new__
_set_thrust = Command.__dict__["thrust_n"].__set__
_set_torque = Command.__dict__["torque_frd_nm"].__set__
_set_command = ControlOutput.__dict__["command"].__set__
_set_limits = ControlOutput.__dict__["limits"].__set__
_set_diagnostics = ControlOutput.__dict__["diagnostics"].__set__


def control_output(
    thrust_n: float, torque_frd_nm: Vec3, limits: Limit, diagnostics: object | None
) -> ControlOutput:
    """``ControlOutput(Command(thrust_n, torque_frd_nm), limits, diagnostics)``, at half the cost.

    The same frozen objects (equal, hashed and printed alike, immutable), filled through their
    slots instead of the dataclass ``__init__``, whose ``object.__setattr__`` per field is
    about a sixth of a UC-FAS step (``benchmarks/bench_instructions.py``). No checks: for a
    controller's hot path, with values it has already checked.
    """
    cmd = _new_object(Command)
    _set_thrust(cmd, thrust_n)
    _set_torque(cmd, torque_frd_nm)
    out = _new_object(ControlOutput)
    _set_command(out, cmd)
    _set_limits(out, limits)
    _set_diagnostics(out, diagnostics)
    return out


@runtime_checkable
class Controller(Protocol):
    """What the bridge, the in-process simulation and the benchmark harness drive.

    ``compute`` must never raise and never return a non-finite or unbounded command:
    bad input yields a bounded fallback command with a guard flag in ``limits``.
    """

    name: str

    def compute(self, state: VehicleState, reference: ReferenceSample) -> ControlOutput:
        """Map the current state and reference sample to a command."""
        ...

    def reset(self) -> None:
        """Forget internal state (integrators, filters) before a new run."""
        ...


class FlightPhase(enum.Enum):
    """Where in the flight plan a control step was taken."""

    PREFLIGHT = "preflight"  # streaming before OFFBOARD/arming, on the ground
    TAKEOFF = "takeoff"  # climbing to the reference's start
    TRACK = "track"  # flying the reference
    RECOVER = "recover"  # rejoining the plan after stale state or a failsafe (not tracking)
    HOLD = "hold"  # holding the reference's end point
    LAND = "land"  # descending to the ground
    FALLBACK = "fallback"  # stale state or guard: hold-level setpoints


@dataclass(frozen=True, slots=True)
class StepRecord:
    """One control step of the bridge, as recorded to the log (topic ``/ucfas/step``).

    Attributes:
        step: step counter from 0.
        phase: flight-plan phase.
        state: the state the controller saw (built from MAVLink telemetry).
        reference: the reference sample it tracked.
        output: the controller's output (command, limits, diagnostics).
        state_received_ns: host wall time the state's last message arrived [ns since epoch].
        setpoint_sent_ns: host wall time the setpoint went out [ns since epoch].
        compute_s: controller compute time [s].
        state_age_s: age of the state when the controller used it [s].
    """

    step: int
    phase: FlightPhase
    state: VehicleState
    reference: ReferenceSample
    output: ControlOutput
    state_received_ns: int
    setpoint_sent_ns: int
    compute_s: float
    state_age_s: float

    @property
    def latency_s(self) -> float:
        """State-received-to-setpoint-sent latency [s]."""
        return (self.setpoint_sent_ns - self.state_received_ns) * 1e-9


class Direction(enum.Enum):
    """Direction of a MAVLink frame as seen from the recording host."""

    RX = "rx"
    TX = "tx"
