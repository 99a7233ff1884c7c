"""From a thrust/torque :class:`~ucfas_mav.core.types.Command` to a MAVLink setpoint record.

The encoders are pure: (state, command) -> :class:`ActuatorSetpoint` or
:class:`RatesSetpoint`, plain values; the link packs them
(:meth:`ucfas_mav.mavlink.link.MavLink.send_setpoint`).

Two output modes:

``thrust-torque`` (SET_ACTUATOR_CONTROL_TARGET #139, group 0)
    ``controls[0..2] = torque_frd_nm / torque_max_nm`` (FRD roll, pitch, yaw) in [-1, 1],
    ``controls[3] = thrust_n / thrust_max_n`` in [0, 1]. The scales are the bundled
    vehicle's ``UCF_TRQ_MAX_X/Y/Z`` and ``UCF_THR_MAX`` parameters.

``rates-thrust`` (SET_ATTITUDE_TARGET #82, type_mask 128 = ATTITUDE_IGNORE)
    What PX4 (v1.14+) and ArduPilot (GUIDED) accept. With the autopilot's rate-loop
    parameters (:class:`~ucfas_mav.mavlink.rate_inversion.RateSetpointInverter`): the
    setpoint whose mean torque through that PID loop over the period is the command.
    Without them (an ideal, deadbeat rate loop): the body rates the commanded torque
    produces one control period ahead, from Euler's equation in FRD,
    ``w_cmd = w + dt J^-1 (tau - w x J w)`` [rad/s]. Either is clamped to the rate limits.
    Thrust normalized as the autopilot's collective thrust setpoint is, relative thrust
    linear in newtons, ``T / (m g) * hover_thrust``, clamped to [0, 1]: PX4 and ArduCopter
    apply their thrust curves (THR_MDL_FAC, MOT_THST_EXPO) themselves after allocation.

Every value sent is finite and clamped: a non-finite command is replaced by the
level-hover command (zero torque, hover thrust) and counted.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from ucfas_mav.core.types import ZERO3, Command, Vec3, VehicleState
from ucfas_mav.mavlink.rate_inversion import RateSetpointInverter

#: SET_ATTITUDE_TARGET type_mask: ignore the attitude quaternion, use body rates + thrust.
ATTITUDE_IGNORE = 128
#: PX4's default MC_ROLLRATE_MAX / MC_PITCHRATE_MAX (220 deg/s) and MC_YAWRATE_MAX (200 deg/s).
DEFAULT_RATE_MAX_RADPS: Vec3 = (math.radians(220.0), math.radians(220.0), math.radians(200.0))


class OutputMode(str, enum.Enum):
    """Which MAVLink setpoint carries the controller's command."""

    THRUST_TORQUE = "thrust-torque"
    RATES_THRUST = "rates-thrust"


@dataclass(frozen=True, slots=True)
class ActuatorSetpoint:
    """What SET_ACTUATOR_CONTROL_TARGET (group 0) carries.

    Attributes:
        time_us: vehicle time of the state it answers [us].
        controls: 8 normalized controls: FRD roll, pitch, yaw torque in [-1, 1], thrust in
            [0, 1], then four zeros.
    """

    time_us: int
    controls: tuple[float, float, float, float, float, float, float, float]


@dataclass(frozen=True, slots=True)
class RatesSetpoint:
    """What SET_ATTITUDE_TARGET with type_mask :data:`ATTITUDE_IGNORE` carries.

    Attributes:
        time_boot_ms: vehicle time of the state it answers [ms], wrapped to uint32.
        rates_frd_radps: body rates FRD [rad/s].
        thrust: normalized collective thrust [0, 1].
    """

    time_boot_ms: int
    rates_frd_radps: Vec3
    thrust: float


Setpoint = ActuatorSetpoint | RatesSetpoint


#: Zero thrust, zero torque: what is streamed before the control mode is on and after touchdown.
IDLE_COMMAND = Command(0.0, ZERO3)


def _time_us(state: VehicleState) -> int:
    return round(state.time_s * 1e6)


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


@dataclass(slots=True)
class SetpointCounters:
    """How often the encoder had to intervene.

    Attributes:
        sent: setpoints encoded.
        clamped: setpoints with at least one value clamped to its range.
        nonfinite: commands with a NaN/Inf replaced by the level-hover command.
    """

    sent: int = 0
    clamped: int = 0
    nonfinite: int = 0


def _command_finite(cmd: Command) -> bool:
    t = cmd.torque_frd_nm
    return math.isfinite(cmd.thrust_n) and math.isfinite(t[0]) and math.isfinite(t[1]) and math.isfinite(t[2])


@dataclass(slots=True)
class ThrustTorqueEncoder:
    """SET_ACTUATOR_CONTROL_TARGET group 0 normalized by the vehicle's scales.

    Attributes:
        thrust_max_n: thrust at throttle 1.0 [N] (``UCF_THR_MAX``), thrust = throttle * this.
        torque_max_nm: torque at normalized +-1 about FRD x, y, z [N m] (``UCF_TRQ_MAX_*``).
        hover_thrust_n: thrust used when a command is not finite [N].
    """

    thrust_max_n: float
    torque_max_nm: Vec3
    hover_thrust_n: float
    counters: SetpointCounters = field(default_factory=SetpointCounters)

    def __post_init__(self) -> None:
        vals = (self.thrust_max_n, *self.torque_max_nm, self.hover_thrust_n)
        if not all(math.isfinite(v) for v in vals) or self.thrust_max_n <= 0 or min(self.torque_max_nm) <= 0:
            raise ValueError(f"actuator scales must be finite and positive, got {vals}")

    def controls(self, cmd: Command) -> tuple[list[float], bool]:
        """The 8 normalized controls for ``cmd`` and whether any was clamped."""
        if not _command_finite(cmd):
            self.counters.nonfinite += 1
            cmd = Command(self.hover_thrust_n, (0.0, 0.0, 0.0))
        tx, ty, tz = cmd.torque_frd_nm
        sx, sy, sz = self.torque_max_nm
        raw = (tx / sx, ty / sy, tz / sz, cmd.thrust_n / self.thrust_max_n)
        out = [
            _clamp(raw[0], -1.0, 1.0),
            _clamp(raw[1], -1.0, 1.0),
            _clamp(raw[2], -1.0, 1.0),
            _clamp(raw[3], 0.0, 1.0),
            0.0,
            0.0,
            0.0,
            0.0,
        ]
        clamped = out[0] != raw[0] or out[1] != raw[1] or out[2] != raw[2] or out[3] != raw[3]
        return out, clamped

    def setpoint(self, state: VehicleState, cmd: Command) -> ActuatorSetpoint:
        """The setpoint for ``cmd`` answering ``state`` (only its time is used)."""
        controls, clamped = self.controls(cmd)
        self.counters.sent += 1
        if clamped:
            self.counters.clamped += 1
        return ActuatorSetpoint(_time_us(state), tuple(controls))  # type: ignore[arg-type]

    def idle_setpoint(self, state: VehicleState) -> ActuatorSetpoint:
        """Zero thrust and torque (:data:`IDLE_COMMAND`) answering ``state``."""
        return self.setpoint(state, IDLE_COMMAND)

    def reset_rate_loop(self) -> None:
        """Nothing to reset: no autopilot rate loop lies between this setpoint and the motors."""


@dataclass(slots=True)
class RatesThrustEncoder:
    """SET_ATTITUDE_TARGET body rates + normalized thrust (type_mask ATTITUDE_IGNORE).

    Attributes:
        mass_kg: vehicle mass [kg]; gravity_mps2: g [m/s^2].
        inertia_kgm2: principal inertia (Jx, Jy, Jz) about FRD axes [kg m^2].
        hover_thrust: normalized thrust that hovers (PX4 ``MPC_THR_HOVER``,
            ArduPilot ``MOT_THST_HOVER``) in (0, 1).
        period_s: control period dt [s]: the rates are those reached dt ahead.
        rate_max_radps: per-axis body-rate limits (FRD) [rad/s].
        inverter: the autopilot's rate loop inverted (None: an ideal, deadbeat rate loop).
        setpoint_delay_s: from a state's measurement to its setpoint's arrival at the rate
            loop [s] (the link both ways), modelled by the inverter.
    """

    mass_kg: float
    gravity_mps2: float
    inertia_kgm2: Vec3
    hover_thrust: float
    period_s: float
    rate_max_radps: Vec3 = DEFAULT_RATE_MAX_RADPS
    counters: SetpointCounters = field(default_factory=SetpointCounters)
    inverter: RateSetpointInverter | None = None
    setpoint_delay_s: float = 0.0

    def reset_rate_loop(self) -> None:
        """The autopilot's rate loop starts afresh (armed in the control mode): so does its model."""
        if self.inverter is not None:
            self.inverter.reset()

    def __post_init__(self) -> None:
        vals = (
            self.mass_kg,
            self.gravity_mps2,
            *self.inertia_kgm2,
            self.hover_thrust,
            self.period_s,
            *self.rate_max_radps,
        )
        if not all(math.isfinite(v) and v > 0 for v in vals):
            raise ValueError(f"rates-thrust parameters must be finite and positive, got {vals}")
        if not 0.0 < self.hover_thrust < 1.0:
            raise ValueError(f"hover thrust must be in (0, 1), got {self.hover_thrust}")

    def rates_thrust(self, state: VehicleState, cmd: Command) -> tuple[Vec3, float, bool]:
        """Body rates FRD [rad/s] one period ahead, normalized thrust [0, 1], clamped flag."""
        if not _command_finite(cmd) or not state.is_finite():
            self.counters.nonfinite += 1
            return (0.0, 0.0, 0.0), self.hover_thrust, True
        p, q, r = state.rates_frd_radps
        jx, jy, jz = self.inertia_kgm2
        tx, ty, tz = cmd.torque_frd_nm
        dt = self.period_s
        if self.inverter is not None:
            z = state.position_ned_m[2]
            v = state.velocity_ned_mps
            landed = z > -1e-4 and abs(v[0]) + abs(v[1]) + abs(v[2]) < 1e-4  # resting at the origin's level
            wx, wy, wz = self.inverter.rates(
                (p, q, r), (tx, ty, tz), dt, landed, state.time_s, self.setpoint_delay_s
            )
        else:
            # J w' = tau - w x (J w), component-wise for a principal-axis inertia.
            wx = p + dt * (tx - (jz - jy) * q * r) / jx
            wy = q + dt * (ty - (jx - jz) * p * r) / jy
            wz = r + dt * (tz - (jy - jx) * p * q) / jz
        mx, my, mz = self.rate_max_radps
        thrust_raw = cmd.thrust_n / (self.mass_kg * self.gravity_mps2) * self.hover_thrust
        rates = (_clamp(wx, -mx, mx), _clamp(wy, -my, my), _clamp(wz, -mz, mz))
        thrust = _clamp(thrust_raw, 0.0, 1.0)
        clamped = rates[0] != wx or rates[1] != wy or rates[2] != wz or thrust != thrust_raw
        return rates, thrust, clamped

    def setpoint(self, state: VehicleState, cmd: Command) -> RatesSetpoint:
        """The setpoint for ``cmd`` given the current ``state``."""
        rates, thrust, clamped = self.rates_thrust(state, cmd)
        self.counters.sent += 1
        if clamped:
            self.counters.clamped += 1
        return RatesSetpoint((_time_us(state) // 1000) & 0xFFFFFFFF, rates, thrust)

    def idle_setpoint(self, state: VehicleState) -> RatesSetpoint:
        """Zero thrust and zero body rates: the setpoint of :data:`IDLE_COMMAND` from rest.

        (Not from the measured rates: one period ahead of them under zero torque is the
        rotation the vehicle has, which an idle setpoint must not ask to keep.)
        """
        s = state
        rest = VehicleState(s.time_s, s.position_ned_m, s.velocity_ned_mps, s.euler_rad, ZERO3)
        return self.setpoint(rest, IDLE_COMMAND)


SetpointEncoder = ThrustTorqueEncoder | RatesThrustEncoder


class HoldLevel:
    """Hold-level fallback for when the vehicle's state is stale.

    Dead-reckons attitude (Z-Y-X Euler, rad) and FRD body rates (rad/s) from the last
    good state with the rigid body's rotational dynamics under its own commands, and
    commands a PD law that levels the vehicle and stops its rotation, with the thrust
    that holds altitude at the predicted tilt (bounded by 1.5 weight and thrust_max_n).

    Args:
        mass_kg, gravity_mps2, inertia_kgm2: vehicle parameters (SI, FRD).
        thrust_max_n: thrust limit [N]; torque_max_nm: torque limits (FRD) [N m].
        period_s: fallback step [s].
        natural_freq_radps: bandwidth of the levelling PD [rad/s] (critically damped).
    """

    def __init__(
        self,
        mass_kg: float,
        gravity_mps2: float,
        inertia_kgm2: Vec3,
        thrust_max_n: float,
        torque_max_nm: Vec3,
        period_s: float,
        natural_freq_radps: float = 4.0,
    ) -> None:
        self._weight = mass_kg * gravity_mps2
        self._j = inertia_kgm2
        self._tmax = thrust_max_n
        self._qmax = torque_max_nm
        self._dt = period_s
        self._kp = natural_freq_radps**2
        self._kd = 2.0 * natural_freq_radps
        self.state: VehicleState | None = None

    def start(self, last_state: VehicleState) -> None:
        """Begin dead reckoning from the last good state."""
        self.state = last_state

    def step(self) -> tuple[VehicleState, Command]:
        """The predicted state now and the levelling command for the next period."""
        s = self.state
        if s is None:
            raise RuntimeError("HoldLevel.step() before start()")
        roll, pitch, yaw = s.euler_rad
        p, q, r = s.rates_frd_radps
        if not s.is_finite():
            roll = pitch = p = q = r = 0.0
            yaw = 0.0
        jx, jy, jz = self._j
        qx, qy, qz = self._qmax
        tx = _clamp(jx * (-self._kp * roll - self._kd * p), -qx, qx)
        ty = _clamp(jy * (-self._kp * pitch - self._kd * q), -qy, qy)
        tz = _clamp(jz * (-self._kd * r), -qz, qz)
        tilt = max(math.cos(roll) * math.cos(pitch), 0.5)
        thrust = _clamp(self._weight / tilt, 0.0, min(self._tmax, 1.5 * self._weight))
        cmd = Command(thrust, (tx, ty, tz))
        # Propagate one period with the commanded torque (explicit Euler is plenty here).
        dt = self._dt
        dp = (tx - (jz - jy) * q * r) / jx
        dq = (ty - (jx - jz) * p * r) / jy
        dr = (tz - (jy - jx) * p * q) / jz
        sr, cr = math.sin(roll), math.cos(roll)
        cp = max(math.cos(pitch), 1e-3)
        tp = math.sin(pitch) / cp
        droll = p + (sr * q + cr * r) * tp
        dpitch = cr * q - sr * r
        dyaw = (sr * q + cr * r) / cp
        current = s
        self.state = VehicleState(
            time_s=s.time_s + dt,
            position_ned_m=s.position_ned_m,
            velocity_ned_mps=s.velocity_ned_mps,
            euler_rad=(roll + dt * droll, pitch + dt * dpitch, yaw + dt * dyaw),
            rates_frd_radps=(p + dt * dp, q + dt * dq, r + dt * dr),
        )
        return current, cmd
