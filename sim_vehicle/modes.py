"""Flight modes, arming and the offboard state machine of the bundled vehicle (PX4 / ArduPilot).

The machine is pure logic on sim time (seconds): it never touches the physics. The server
feeds it (setpoints received, landed or not, time) and reads back what should fly the
vehicle (:class:`Behaviour`) and what the heartbeat shows (custom_mode, base_mode,
system_status).

PX4 profile (custom_mode = main << 16 | sub << 24):

* Boots in AUTO.LOITER (Hold), disarmed.
* OFFBOARD (main 6) is accepted while the offboard signal is live: the last setpoint
  (proof of life) is younger than COM_OF_LOSS_T, as commander's ``offboardCheck.cpp``
  has it (``now < offboard_control_mode.timestamp + COM_OF_LOSS_T``). There is no minimum
  stream duration: one setpoint just before the mode switch suffices (MAVSDK's
  ``offboard.set_*()`` then ``offboard.start()``); the docs' "2 Hz" is only the rate that
  stays inside COM_OF_LOSS_T. Otherwise COMMAND_ACK TEMPORARILY_REJECTED.
* In OFFBOARD, setpoints lost for COM_OF_LOSS_T -> failsafe AUTO.LOITER (hold position,
  system_status CRITICAL while armed) -> after UCF_FS_HOLD_T in AUTO.LAND -> disarm
  COM_DISARM_LAND after touchdown. Setpoints resuming do not bring OFFBOARD back: the
  client must ask again (as PX4).
* POSCTL (3), AUTO.LOITER (4/3), AUTO.TAKEOFF (4/2), AUTO.LAND (4/6) are available;
  MANUAL, ALTCTL, ACRO, STABILIZED, RATTITUDE need a remote control and are DENIED;
  anything else is UNSUPPORTED.
* Arming (COMPONENT_ARM_DISARM, param2 21196 forces): refused in AUTO.LAND (its mode
  requirement ``mode_req_prevent_arming``, ``ModeUtil/mode_requirements.cpp``), in the air,
  in OFFBOARD without the offboard signal; disarming refused in the air. Commander answers a
  refused arm or disarm TEMPORARILY_REJECTED (``Commander.cpp``: ``arming_res ==
  TRANSITION_DENIED``); a param1 other than 0 / 1 DENIED.
* NAV_TAKEOFF only switches to AUTO.TAKEOFF (``Commander.cpp``), armed or not; arming in
  AUTO.TAKEOFF starts the climb. On disarm the mode returns to the last mode the user asked
  for that does not prevent arming and is not a takeoff (``UserModeIntention::onDisarm``),
  AUTO.LOITER at boot: after a landing the vehicle can be armed again at once (OFFBOARD is
  restored only while its signal is live, else AUTO.LOITER: a simplification of PX4's
  fallback for a mode that cannot run).

ArduPilot (ArduCopter) profile (custom_mode = mode number):

* Boots in STABILIZE (0), disarmed. GUIDED 4, GUIDED_NOGPS 20, LOITER 5, LAND 9 and
  BRAKE 17 are available (others UNSUPPORTED). Attitude/rate setpoints fly the vehicle in
  GUIDED and GUIDED_NOGPS; GUIDED without them holds position, GUIDED_NOGPS levels and
  holds altitude. Without setpoints for GUID_TIMEOUT the vehicle levels and holds altitude
  (mode unchanged) until setpoints return.
* Arming refusals answer MAV_RESULT_FAILED (as ArduPilot): not armable in LAND, in the
  air, or disarming in the air (force 21196 overrides).
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass

from sim_vehicle.mavlink_io import mavlink2

M = mavlink2

#: COMPONENT_ARM_DISARM param2 that forces arming/disarming (PX4 and ArduPilot).
FORCE_MAGIC = 21196.0
#: Events the mode machine keeps (older ones drop out; a command flood never grows memory).
EVENTS_KEPT = 1000


class Profile(enum.Enum):
    """Which autopilot the vehicle impersonates."""

    PX4 = "px4"
    ARDUPILOT = "ardupilot"


class Behaviour(enum.Enum):
    """What flies the vehicle right now."""

    IDLE = "idle"  # motors off (disarmed) or idling on the ground
    SETPOINT = "setpoint"  # the client's actuator / attitude / rate setpoints
    HOLD = "hold"  # hold a captured position (PX4 Hold/Position, ArduPilot LOITER/GUIDED)
    LEVEL_HOLD = "level_hold"  # level attitude, hold altitude (ArduPilot guided timeout)
    TAKEOFF = "takeoff"  # climb to the takeoff altitude above the takeoff point, then hold
    LAND = "land"  # descend at the landing speed, disarm after touchdown


@dataclass(frozen=True, slots=True)
class ModeSpec:
    """One flight mode of a profile.

    Attributes:
        name: display name (PX4 ``AUTO.LOITER`` style, ArduPilot ``GUIDED``).
        custom_mode: HEARTBEAT custom_mode value.
        behaviour: what the vehicle does in it.
        accepts_setpoints: client setpoints fly the vehicle in this mode.
        armable: arming allowed (without force).
    """

    name: str
    custom_mode: int
    behaviour: Behaviour
    accepts_setpoints: bool = False
    armable: bool = True


def px4_custom_mode(main: int, sub: int = 0) -> int:
    """PX4 custom_mode encoding: main mode in bits 16-23, sub mode in bits 24-31."""
    return ((main & 0xFF) << 16) | ((sub & 0xFF) << 24)


PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_MAIN_ACRO, PX4_MAIN_OFFBOARD, PX4_MAIN_STABILIZED, PX4_MAIN_RATTITUDE = 5, 6, 7, 8
PX4_SUB_TAKEOFF, PX4_SUB_LOITER, PX4_SUB_LAND = 2, 3, 6

PX4_MODES: dict[str, ModeSpec] = {
    "POSCTL": ModeSpec("POSCTL", px4_custom_mode(PX4_MAIN_POSCTL), Behaviour.HOLD),
    "AUTO.LOITER": ModeSpec("AUTO.LOITER", px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_LOITER), Behaviour.HOLD),
    "AUTO.TAKEOFF": ModeSpec(
        "AUTO.TAKEOFF", px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_TAKEOFF), Behaviour.TAKEOFF
    ),
    "AUTO.LAND": ModeSpec(
        "AUTO.LAND", px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_LAND), Behaviour.LAND, armable=False
    ),
    "OFFBOARD": ModeSpec(
        "OFFBOARD", px4_custom_mode(PX4_MAIN_OFFBOARD), Behaviour.SETPOINT, accepts_setpoints=True
    ),
}
_PX4_RC_MAINS = {PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_ACRO, PX4_MAIN_STABILIZED, PX4_MAIN_RATTITUDE}

AP_STABILIZE, AP_GUIDED, AP_LOITER, AP_LAND, AP_BRAKE, AP_GUIDED_NOGPS = 0, 4, 5, 9, 17, 20
AP_MODES: dict[str, ModeSpec] = {
    "STABILIZE": ModeSpec("STABILIZE", AP_STABILIZE, Behaviour.LEVEL_HOLD),
    "GUIDED": ModeSpec("GUIDED", AP_GUIDED, Behaviour.HOLD, accepts_setpoints=True),
    "LOITER": ModeSpec("LOITER", AP_LOITER, Behaviour.HOLD),
    "LAND": ModeSpec("LAND", AP_LAND, Behaviour.LAND, armable=False),
    "BRAKE": ModeSpec("BRAKE", AP_BRAKE, Behaviour.HOLD),
    "GUIDED_NOGPS": ModeSpec("GUIDED_NOGPS", AP_GUIDED_NOGPS, Behaviour.LEVEL_HOLD, accepts_setpoints=True),
}

#: ArduCopter modes whose heartbeat base_mode has MAV_MODE_FLAG_GUIDED_ENABLED.
_AP_GUIDED_FLAG_MODES = frozenset({AP_GUIDED, AP_LOITER, AP_BRAKE})


@dataclass(slots=True)
class Timeouts:
    """Times the mode machine uses [s] (mirrors of the vehicle's parameters).

    Attributes:
        offboard_loss_s: COM_OF_LOSS_T, PX4 offboard setpoint loss timeout.
        failsafe_hold_s: UCF_FS_HOLD_T, hold time in AUTO.LOITER before AUTO.LAND.
        disarm_after_land_s: COM_DISARM_LAND, landed time before the automatic disarm.
        guided_timeout_s: GUID_TIMEOUT, ArduPilot attitude-target timeout.
    """

    offboard_loss_s: float = 1.0
    failsafe_hold_s: float = 5.0
    disarm_after_land_s: float = 2.0
    guided_timeout_s: float = 3.0


@dataclass(frozen=True, slots=True)
class Answer:
    """Result of a mode or arming request: a MAV_RESULT and a reason for STATUSTEXT."""

    result: int
    reason: str = ""

    @property
    def accepted(self) -> bool:
        return self.result == M.MAV_RESULT_ACCEPTED


ACCEPTED = Answer(M.MAV_RESULT_ACCEPTED)


class ModeMachine:
    """Mode / arming / offboard state machine on sim time.

    Args:
        profile: PX4 or ArduPilot behaviour.
        timeouts: the timing parameters (the object is kept: the server updates it when
            a parameter changes).
    """

    def __init__(self, profile: Profile, timeouts: Timeouts | None = None) -> None:
        self.profile = profile
        self.timeouts = timeouts or Timeouts()
        self.modes = PX4_MODES if profile is Profile.PX4 else AP_MODES
        self.mode: ModeSpec = self.modes["AUTO.LOITER" if profile is Profile.PX4 else "STABILIZE"]
        #: PX4: where the mode goes on disarm (UserModeIntention::_nav_state_after_disarming).
        self._mode_after_disarm: ModeSpec = self.mode
        self.armed = False
        #: PX4 offboard-loss failsafe in progress (hold, then land).
        self.failsafe = False
        self._failsafe_since_s = 0.0
        self._landed_since_s: float | None = None
        self._last_setpoint_s: float | None = None
        #: Bumped whenever the behaviour's target must be recaptured (mode change, etc.).
        self.epoch = 0
        #: The newest :data:`EVENTS_KEPT` events (a ring buffer); ``events_total`` counts all.
        self.events: deque[str] = deque(maxlen=EVENTS_KEPT)
        self.events_total = 0
        #: ArduPilot GUIDED takeoff in progress (climbing to the takeoff altitude).
        self.takeoff_pending = False

    # ------------------------------------------------------------ heartbeat view
    @property
    def custom_mode(self) -> int:
        return self.mode.custom_mode

    @property
    def base_mode(self) -> int:
        """PX4: CUSTOM_MODE_ENABLED (+ SAFETY_ARMED). ArduCopter (GCS_MAVLINK_Copter::base_mode)
        also sets STABILIZE_ENABLED and MANUAL_INPUT_ENABLED always, GUIDED_ENABLED in its
        position-controlled modes (GUIDED, LOITER, BRAKE here; not GUIDED_NOGPS)."""
        flags = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if self.profile is Profile.ARDUPILOT:
            flags |= M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            if self.mode.custom_mode in _AP_GUIDED_FLAG_MODES:
                flags |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        if self.armed:
            flags |= M.MAV_MODE_FLAG_SAFETY_ARMED
        return flags

    @property
    def system_status(self) -> int:
        if not self.armed:
            return M.MAV_STATE_STANDBY
        return M.MAV_STATE_CRITICAL if self.failsafe else M.MAV_STATE_ACTIVE

    @property
    def autopilot(self) -> int:
        return M.MAV_AUTOPILOT_PX4 if self.profile is Profile.PX4 else M.MAV_AUTOPILOT_ARDUPILOTMEGA

    # ------------------------------------------------------------------ streams
    def note_setpoint(self, t_s: float) -> None:
        """A setpoint addressed to us arrived (proof of life), whether applied or not."""
        if self.takeoff_pending and self.profile is Profile.ARDUPILOT:
            self.takeoff_pending = False  # attitude targets take over from the takeoff
            self.epoch += 1
        self._last_setpoint_s = t_s

    def guided_reinit(self) -> None:
        """ArduCopter ``mode_guided.init(true)`` after an invalid attitude target: the setpoint
        is dropped, GUIDED holds position, GUIDED_NOGPS levels and holds altitude."""
        if self._last_setpoint_s is not None:
            self._last_setpoint_s = None
            self.epoch += 1

    def offboard_signal(self, t_s: float) -> bool:
        """PX4's offboard signal: the last setpoint is younger than COM_OF_LOSS_T.

        commander ``HealthAndArmingChecks/checks/offboardCheck.cpp``: ``data_is_recent =
        now < timestamp + COM_OF_LOSS_T`` (strict).
        """
        last = self._last_setpoint_s
        return last is not None and t_s - last < self.timeouts.offboard_loss_s

    def setpoint_age_s(self, t_s: float) -> float:
        """Time since the last setpoint [s] (inf if none ever)."""
        return math.inf if self._last_setpoint_s is None else t_s - self._last_setpoint_s

    def behaviour(self, t_s: float) -> Behaviour:
        """What flies the vehicle at ``t_s`` (call after :meth:`update`)."""
        if not self.armed:
            return Behaviour.IDLE
        if self.takeoff_pending and self.mode.name == "GUIDED":
            return Behaviour.TAKEOFF
        if self.mode.accepts_setpoints and self._last_setpoint_s is not None:
            if self.profile is Profile.PX4:
                return Behaviour.SETPOINT
            if self.setpoint_age_s(t_s) <= self.timeouts.guided_timeout_s:
                return Behaviour.SETPOINT
            return Behaviour.LEVEL_HOLD
        return self.mode.behaviour

    # --------------------------------------------------------------- requests
    def _set_mode(self, spec: ModeSpec, why: str = "") -> None:
        if spec is not self.mode:
            self.mode = spec
            self.takeoff_pending = False
            self.epoch += 1
            self._note(f"mode {spec.name}{': ' + why if why else ''}")

    def _note(self, text: str) -> None:
        self.events.append(text)
        self.events_total += 1

    def request_mode(self, custom_mode: int, t_s: float) -> Answer:
        """DO_SET_MODE / SET_MODE with the custom-mode flag: switch or refuse."""
        spec = next((m for m in self.modes.values() if m.custom_mode == custom_mode), None)
        if self.profile is Profile.PX4:
            main = (custom_mode >> 16) & 0xFF
            sub = (custom_mode >> 24) & 0xFF
            if spec is None and main in (PX4_MAIN_POSCTL, PX4_MAIN_OFFBOARD) and sub != 0:
                spec = next((m for m in self.modes.values() if m.custom_mode == px4_custom_mode(main)), None)
            if spec is None:
                if main in _PX4_RC_MAINS:
                    return Answer(M.MAV_RESULT_DENIED, "mode needs a remote control")
                return Answer(M.MAV_RESULT_UNSUPPORTED, f"mode main {main} sub {sub} not available")
            if spec.name == "OFFBOARD" and not self.offboard_signal(t_s):
                return Answer(
                    M.MAV_RESULT_TEMPORARILY_REJECTED,
                    "OFFBOARD needs a setpoint younger than COM_OF_LOSS_T",
                )
        elif spec is None:
            return Answer(M.MAV_RESULT_UNSUPPORTED, f"mode {custom_mode} not available")
        if spec is not self.mode:
            self.failsafe = False
        if spec.armable and spec.behaviour is not Behaviour.TAKEOFF:
            self._mode_after_disarm = spec
        self._set_mode(spec, "requested")
        return ACCEPTED

    def request_mode_by_name(self, name: str, t_s: float) -> Answer:
        spec = self.modes[name]
        return self.request_mode(spec.custom_mode, t_s)

    def _refuse(self, why: str) -> Answer:
        code = M.MAV_RESULT_TEMPORARILY_REJECTED if self.profile is Profile.PX4 else M.MAV_RESULT_FAILED
        return Answer(code, why)

    def request_arm(self, arm: float, force: bool, landed: bool, t_s: float) -> Answer:
        """COMPONENT_ARM_DISARM: param1 1 arms, 0 disarms; ``force`` skips the checks."""
        if not math.isfinite(arm) or arm not in (0.0, 1.0):
            code = M.MAV_RESULT_DENIED if self.profile is Profile.PX4 else M.MAV_RESULT_FAILED
            return Answer(code, f"arm param1 must be 0 or 1, got {arm}")
        if arm == 1.0:
            if self.armed:
                return ACCEPTED
            if not force:
                if not self.mode.armable:
                    return self._refuse(f"arming denied in {self.mode.name}")
                if not landed:
                    return self._refuse("arming denied: not landed")
                if self._lacks_offboard_signal(t_s):
                    return self._refuse("arming denied: no offboard signal")
            self.armed = True
            self._landed_since_s = None
            self.epoch += 1
            self._note("armed" + (" (forced)" if force else ""))
            return ACCEPTED
        if not self.armed:
            return ACCEPTED
        if not force and not landed:
            return self._refuse("disarming denied: not landed")
        self.disarm("requested" + (" (forced)" if force else ""), t_s)
        return ACCEPTED

    def prearm_ok(self, landed: bool, t_s: float) -> bool:
        """Arming without force would be accepted now (SYS_STATUS MAV_SYS_STATUS_PREARM_CHECK health).

        PX4 reports its arming checks for the current mode there (MAVSDK's
        ``health.is_armable``, QGC's "ready to fly"); this is the same test
        :meth:`request_arm` makes, evaluated whether armed or not.
        """
        if not self.mode.armable or (not landed and not self.armed):
            return False
        return not self._lacks_offboard_signal(t_s)

    def _lacks_offboard_signal(self, t_s: float) -> bool:
        """PX4 OFFBOARD's mode requirement (mode_req_offboard_signal) is not met."""
        return self.profile is Profile.PX4 and self.mode.accepts_setpoints and not self.offboard_signal(t_s)

    def disarm(self, why: str, t_s: float | None = None) -> None:
        if self.armed:
            self.armed = False
            self.failsafe = False
            self.epoch += 1
            self._note(f"disarmed: {why}")
            if self.profile is Profile.PX4:
                back = self._mode_after_disarm
                if back.name == "OFFBOARD" and (t_s is None or not self.offboard_signal(t_s)):
                    back = self.modes["AUTO.LOITER"]
                self._set_mode(back, "after disarm")

    def request_takeoff(self) -> Answer:
        """NAV_TAKEOFF: PX4 switches to AUTO.TAKEOFF (armed or not); ArduPilot climbs in GUIDED."""
        if self.profile is Profile.PX4:
            self.failsafe = False
            self._set_mode(self.modes["AUTO.TAKEOFF"], "takeoff")
            self.epoch += 1
            return ACCEPTED
        if not self.armed:
            return self._refuse("takeoff denied: disarmed")
        if self.mode.name != "GUIDED":
            return self._refuse("takeoff needs GUIDED")
        self.takeoff_pending = True
        self._last_setpoint_s = None  # the takeoff replaces earlier attitude targets
        self.epoch += 1
        return ACCEPTED

    def request_land(self) -> Answer:
        """NAV_LAND: switch to AUTO.LAND / LAND."""
        self.failsafe = False
        self._set_mode(self.modes["AUTO.LAND" if self.profile is Profile.PX4 else "LAND"], "land")
        return ACCEPTED

    def takeoff_done(self) -> None:
        """The takeoff altitude is reached: PX4 goes to AUTO.LOITER (ArduPilot stays GUIDED)."""
        if self.profile is Profile.PX4 and self.mode.name == "AUTO.TAKEOFF":
            self._set_mode(self.modes["AUTO.LOITER"], "takeoff complete")
        elif self.takeoff_pending:
            self.takeoff_pending = False
            self.epoch += 1

    # ----------------------------------------------------------------- update
    def update(self, t_s: float, landed: bool) -> None:
        """Advance timers: offboard loss failsafe, hold -> land, disarm after landing."""
        if self.profile is Profile.PX4:
            if self.mode.name == "OFFBOARD" and self.setpoint_age_s(t_s) > self.timeouts.offboard_loss_s:
                self.failsafe = self.armed
                self._failsafe_since_s = t_s
                self._set_mode(self.modes["AUTO.LOITER"], "offboard setpoints lost")
            elif (
                self.failsafe
                and self.mode.name == "AUTO.LOITER"
                and t_s - self._failsafe_since_s >= self.timeouts.failsafe_hold_s
            ):
                self._set_mode(self.modes["AUTO.LAND"], "failsafe land")
        if self.armed and self.mode.behaviour is Behaviour.LAND and landed:
            if self._landed_since_s is None:
                self._landed_since_s = t_s
            elif t_s - self._landed_since_s >= self.timeouts.disarm_after_land_s:
                self.disarm("landed", t_s)
                self._landed_since_s = None
        else:
            self._landed_since_s = None

    def landed_state(self, landed: bool, t_s: float) -> int:
        """MAV_LANDED_STATE for EXTENDED_SYS_STATE."""
        if landed:
            return M.MAV_LANDED_STATE_ON_GROUND
        b = self.behaviour(t_s)
        if b is Behaviour.TAKEOFF:
            return M.MAV_LANDED_STATE_TAKEOFF
        if b is Behaviour.LAND:
            return M.MAV_LANDED_STATE_LANDING
        return M.MAV_LANDED_STATE_IN_AIR
