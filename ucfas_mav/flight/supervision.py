"""Flight supervision: is the flight still inside its envelope?

Checked on every accepted state of the flight phases (takeoff to landing):

* **tilt**: the angle between the body z axis and the vertical, ``acos(cos(roll) cos(pitch))``,
  beyond ``max_tilt_rad`` (default 60 deg for 0.3 s: PX4's failure detector FD_FAIL_R /
  FD_FAIL_P and their trigger time FD_FAIL_R_TTRI / FD_FAIL_P_TTRI,
  ``src/modules/commander/failure_detector/failure_detector_params.c``; the tilt bounds both
  the roll and the pitch it checks);
* **altitude**: height above the takeoff ground beyond ``max_altitude_m``;
* **tracking error**: the 3-D position error beyond ``max_tracking_error_m``;
* **on the ground during TRACK**: within ``ground_margin_m`` of the ground while the
  reference is over ``2 ground_margin_m`` above it (a vehicle that fell or never lifted).

Each must hold for ``violation_s`` (``ground_s`` for the last) of vehicle time before it
ends the flight, so one outlier does not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ucfas_mav.core.types import FlightPhase, ReferenceSample, VehicleState

_SUPERVISED = frozenset(
    (FlightPhase.TAKEOFF, FlightPhase.TRACK, FlightPhase.RECOVER, FlightPhase.HOLD, FlightPhase.LAND)
)


@dataclass(frozen=True, slots=True)
class FlightEnvelope:
    """Limits beyond which the bridge ends a flight.

    Attributes:
        max_tilt_rad: largest tilt of the body z axis from the vertical [rad].
        max_altitude_m: largest height above the takeoff ground [m].
        max_tracking_error_m: largest 3-D position error [m].
        violation_s: how long a tilt / altitude / error violation must last [s].
        ground_margin_m: height above the ground counted as on the ground [m].
        ground_s: how long the vehicle may sit on the ground during TRACK [s].
        landing_timeout_s: after the plan's end, how long the bridge waits for a
            consistent on-ground state before it disarms [s].
    """

    max_tilt_rad: float = math.radians(60.0)
    max_altitude_m: float = 120.0
    max_tracking_error_m: float = 3.0
    violation_s: float = 0.3
    ground_margin_m: float = 0.2
    ground_s: float = 1.0
    landing_timeout_s: float = 10.0

    def __post_init__(self) -> None:
        for name in (
            "max_tilt_rad",
            "max_altitude_m",
            "max_tracking_error_m",
            "violation_s",
            "ground_margin_m",
            "ground_s",
            "landing_timeout_s",
        ):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"flight envelope {name} must be a finite positive number, got {v}")
        if self.max_tilt_rad > math.pi:
            raise ValueError(f"flight envelope max_tilt_rad must be at most pi, got {self.max_tilt_rad}")


def tilt_rad(euler_rad: tuple[float, float, float]) -> float:
    """Angle between the body z axis and the vertical for Z-Y-X Euler angles [rad]."""
    c = math.cos(euler_rad[0]) * math.cos(euler_rad[1])
    return math.acos(max(-1.0, min(1.0, c)))


def on_ground(state: VehicleState, ground_down_m: float, margin_m: float = 0.15) -> bool:
    """Resting on the ground: within ``margin_m`` of its NED z and slower than 0.3 m/s, in any
    attitude (a vehicle lying on its side is on the ground too)."""
    return (
        abs(state.position_ned_m[2] - ground_down_m) < margin_m and math.hypot(*state.velocity_ned_mps) < 0.3
    )


class FlightSupervisor:
    """Checks each state of a flight against a :class:`FlightEnvelope`.

    Args:
        envelope: the limits.
        ground_down_m: NED z of the takeoff ground [m].
    """

    def __init__(self, envelope: FlightEnvelope, ground_down_m: float) -> None:
        self.envelope = envelope
        self.ground_down_m = ground_down_m
        self._since: dict[str, float] = {}
        self.worst_tilt_rad = 0.0
        self.worst_error_m = 0.0

    def _held(self, key: str, violated: bool, t_s: float, hold_s: float) -> bool:
        if not violated:
            self._since.pop(key, None)
            return False
        t0 = self._since.setdefault(key, t_s)
        return t_s - t0 >= hold_s

    def check(self, phase: FlightPhase, state: VehicleState, ref: ReferenceSample) -> str | None:
        """None while inside the envelope, else why not (one line)."""
        if phase not in _SUPERVISED:
            self._since.clear()
            return None
        env = self.envelope
        t = state.time_s
        tilt = tilt_rad(state.euler_rad)
        self.worst_tilt_rad = max(self.worst_tilt_rad, tilt)
        if self._held("tilt", tilt > env.max_tilt_rad, t, env.violation_s):
            return (
                f"tilt {math.degrees(tilt):.0f} deg beyond the {math.degrees(env.max_tilt_rad):.0f} deg "
                f"envelope for {env.violation_s:g} s ({phase.value})"
            )
        height = self.ground_down_m - state.position_ned_m[2]
        if self._held("altitude", height > env.max_altitude_m, t, env.violation_s):
            return (
                f"altitude {height:.1f} m above the ground beyond the {env.max_altitude_m:g} m envelope "
                f"for {env.violation_s:g} s ({phase.value})"
            )
        err = math.dist(state.position_ned_m, ref.position_ned_m)
        self.worst_error_m = max(self.worst_error_m, err)
        if self._held("error", err > env.max_tracking_error_m, t, env.violation_s):
            return (
                f"tracking error {err:.2f} m beyond the {env.max_tracking_error_m:g} m envelope "
                f"for {env.violation_s:g} s ({phase.value})"
            )
        ref_height = self.ground_down_m - ref.position_ned_m[2]
        grounded = (
            phase is FlightPhase.TRACK
            and height < env.ground_margin_m
            and ref_height > 2.0 * env.ground_margin_m
        )
        if self._held("ground", grounded, t, env.ground_s):
            return (
                f"the vehicle is on the ground during TRACK (reference {ref_height:.1f} m up) "
                f"for {env.ground_s:g} s"
            )
        return None
