"""Telemetry plausibility: is a new vehicle state consistent with the ones before it?

An unsigned MAVLink link lets anyone who can reach the port send ATTITUDE and
LOCAL_POSITION_NED with the vehicle's ids. The bridge believes a state only if

* its time goes forward and stays near the vehicle's clock: in real time, the vehicle
  time minus the host receive time may exceed its largest value seen so far (the offset
  of the least-delayed state) by at most ``clock_tolerance_s``; in lockstep the vehicle
  advances one control period per setpoint, so a state may be at most one period per
  setpoint sent since the last accepted one ahead of it (plus the wall time elapsed, for
  a vehicle that free-runs after its lockstep timeout, and :data:`LOCKSTEP_SLACK_PERIODS`
  for a link that duplicates setpoints);
* position, velocity, attitude and body rates moved no more than the vehicle's physics
  allows over that time: acceleration bounded by ``thrust_max / mass + g`` (plus a drag
  and contact allowance), angular acceleration by ``torque_max / inertia`` per axis, each
  with a small measurement-noise tolerance.

A state that fails is rejected and counted by reason. States that fail only continuity
(never time) but agree with each other for ``reanchor_s`` of vehicle time are accepted
again (a real impact, a position-estimator reset): the filter re-anchors on them. A time
jump is never re-anchored: plan time, and so the decision to land and disarm, never
follows a far-off ``time_boot_ms``.

What this cannot catch: a spoofed state that is itself plausible (close to the real one).
Only MAVLink 2 signing excludes those.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ucfas_mav.core.frames import wrap_pi
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.types import VehicleState


@dataclass(frozen=True, slots=True)
class PlausibilityLimits:
    """Bounds a new state is checked against.

    Attributes:
        accel_max_mps2: largest acceleration magnitude the vehicle can have [m/s^2].
        ang_accel_max_radps2: largest angular acceleration per FRD axis [rad/s^2].
        clock_tolerance_s: real time: how far a state's time may run ahead of the
            vehicle's clock as estimated from earlier states [s].
        position_tol_m: position noise allowance per check [m].
        velocity_tol_mps: velocity noise allowance [m/s].
        attitude_tol_rad: attitude noise allowance [rad].
        rate_tol_radps: body-rate noise allowance [rad/s].
        reanchor_s: vehicle time over which mutually consistent rejected states are
            taken as the truth after a continuity failure [s].
        clock_step_max_s: real time: the most a state may be ahead of the clock estimate
            and still re-anchor it (the first states having been received late) [s].
        clock_reanchor_s: vehicle time over which every state must be ahead by the same
            offset, and none accepted, before the clock estimate moves to it [s].
    """

    accel_max_mps2: float
    ang_accel_max_radps2: tuple[float, float, float]
    clock_tolerance_s: float = 0.05
    position_tol_m: float = 0.25
    velocity_tol_mps: float = 0.5
    attitude_tol_rad: float = 0.15
    rate_tol_radps: float = 1.0
    reanchor_s: float = 0.1
    clock_step_max_s: float = 1.0
    clock_reanchor_s: float = 0.5

    @classmethod
    def for_vehicle(cls, params: VehicleParams, **overrides: float) -> PlausibilityLimits:
        """Bounds from the vehicle's parameters: thrust over mass plus gravity, times 2 for
        drag and ground contact; torque over inertia, times 2 for what the model leaves out."""
        accel = 2.0 * (params.thrust_max_n / params.mass_kg + params.gravity_mps2)
        ang = tuple(2.0 * q / j for q, j in zip(params.torque_max_nm, params.inertia_kgm2, strict=True))
        return cls(accel_max_mps2=accel, ang_accel_max_radps2=ang, **overrides)  # type: ignore[arg-type]


#: Rejection reasons, as counted.
#: Lockstep: periods a state may run ahead of the setpoints sent, beyond one per setpoint. A
#: link that duplicates setpoints (a lossy radio, ``sim-vehicle --link-duplicate``) advances
#: the vehicle once per copy; a far time jump (what a spoofed ``time_boot_ms`` does) stays refused.
LOCKSTEP_SLACK_PERIODS = 4

REASONS = ("time_backwards", "time_ahead", "position_jump", "velocity_jump", "attitude_jump", "rate_jump")


def continuity_failure(
    prev: VehicleState, new: VehicleState, limits: PlausibilityLimits, dt_s: float
) -> str | None:
    """The reason ``new`` cannot follow ``prev`` after ``dt_s`` [s] of vehicle time, or None.

    Each bound plus its noise tolerance: ``|p1 - p0 - v0 dt| <= a_max dt^2 / 2``;
    ``|v1 - v0| <= a_max dt``; per FRD axis ``|w1 - w0| <= alpha_max dt``; each wrapped
    Euler-angle change ``<= k (|w|_max dt + alpha_max dt^2 / 2)`` with ``k = 1 + 2 / cos(theta)``
    bounding the Z-Y-X Euler-rate map at the larger pitch (nearer gimbal lock than 1.3 rad of
    pitch roll and yaw are not bounded).
    """
    dt = max(dt_s, 0.0)
    a = limits.accel_max_mps2
    p0, p1, v0, v1 = prev.position_ned_m, new.position_ned_m, prev.velocity_ned_mps, new.velocity_ned_mps
    dp = math.dist(p1, (p0[0] + v0[0] * dt, p0[1] + v0[1] * dt, p0[2] + v0[2] * dt))
    if dp > 0.5 * a * dt * dt + limits.position_tol_m:
        return "position_jump"
    if math.dist(v1, v0) > a * dt + limits.velocity_tol_mps:
        return "velocity_jump"
    alpha = limits.ang_accel_max_radps2
    w0, w1 = prev.rates_frd_radps, new.rates_frd_radps
    for k in range(3):
        if abs(w1[k] - w0[k]) > alpha[k] * dt + limits.rate_tol_radps:
            return "rate_jump"
    w_max = max(max(abs(x) for x in w0), max(abs(x) for x in w1))
    alpha_max = max(alpha)
    pitch = max(abs(prev.euler_rad[1]), abs(new.euler_rad[1]))
    if pitch < 1.3:
        k = 1.0 + 2.0 / math.cos(pitch)
        bound = k * (w_max * dt + 0.5 * alpha_max * dt * dt) + limits.attitude_tol_rad
        for k in range(3):
            if abs(wrap_pi(new.euler_rad[k] - prev.euler_rad[k])) > bound:
                return "attitude_jump"
    return None


class TelemetryFilter:
    """Accepts or rejects each new vehicle state (see the module docstring).

    Args:
        limits: the bounds.
        lockstep: the vehicle advances one ``period_s`` per setpoint.
        period_s: control period [s].
    """

    def __init__(self, limits: PlausibilityLimits, *, lockstep: bool, period_s: float) -> None:
        self.limits = limits
        self.lockstep = lockstep
        self.period_s = period_s
        self.last: VehicleState | None = None
        self._last_rx_s = 0.0
        self._best_offset_s = -math.inf
        self._candidate: VehicleState | None = None
        self._candidate_since_s = 0.0
        # real time: (latest state, largest offset, vehicle time of the first) of a run ahead of the clock
        self._clock_candidate: tuple[VehicleState, float, float] | None = None
        self.rejected: dict[str, int] = dict.fromkeys(REASONS, 0)
        self.reanchored = 0

    @property
    def rejected_total(self) -> int:
        """States rejected so far."""
        return sum(self.rejected.values())

    def check(self, state: VehicleState, rx_s: float, setpoints_since: int = 1) -> str | None:
        """None to accept ``state`` (received at host time ``rx_s`` [s]), else the reason.

        ``setpoints_since``: setpoints sent since the last accepted state (lockstep bound).
        A state at the same time as the last accepted one (a re-delivery) is accepted.
        """
        last = self.last
        if last is None:
            self._accept(state, rx_s)
            return None
        dt = state.time_s - last.time_s
        if dt < 0.0:
            return self._reject("time_backwards")
        if self.lockstep:
            ahead = dt - max(setpoints_since, 1) * self.period_s - max(rx_s - self._last_rx_s, 0.0)
            if ahead > 1e-3 + LOCKSTEP_SLACK_PERIODS * self.period_s:
                return self._reject("time_ahead")
        elif state.time_s - rx_s > self._best_offset_s + self.limits.clock_tolerance_s and not (
            self._clock_reanchors(state, rx_s)
        ):
            return self._reject("time_ahead")
        reason = continuity_failure(last, state, self.limits, dt)
        if reason is None:
            self._candidate = None
            self._accept(state, rx_s)
            return None
        cand = self._candidate
        if (
            cand is not None
            and state.time_s >= cand.time_s
            and continuity_failure(cand, state, self.limits, state.time_s - cand.time_s) is None
        ):
            if state.time_s - self._candidate_since_s >= self.limits.reanchor_s:
                self._candidate = None
                self.reanchored += 1
                self._accept(state, rx_s)
                return None
            self._candidate = state
            return self._reject(reason)
        self._candidate = state
        self._candidate_since_s = state.time_s
        return self._reject(reason)

    def _clock_reanchors(self, state: VehicleState, rx_s: float) -> bool:
        """Real time: a state ahead of the clock estimate. True when it and every state
        before it for ``clock_reanchor_s`` (none accepted) were ahead of the estimate by at
        most ``clock_step_max_s`` and continuous with each other: the states the estimate
        was made from had been received late (a stall of the bridge, a burst queued during
        the handshake), and the estimate moves to the least-delayed state of that run (the
        largest offset: a late read only lowers a state's offset, so the run's states need
        not agree with each other, which a loaded host's jittery reads would never let them
        do). A far time jump never re-anchors; nor does a stream interleaved with another
        (they are not continuous with each other)."""
        lim = self.limits
        offset = state.time_s - rx_s
        if offset - self._best_offset_s > lim.clock_step_max_s:
            self._clock_candidate = None
            return False
        cand = self._clock_candidate
        if (
            cand is not None
            and state.time_s >= cand[0].time_s
            and continuity_failure(cand[0], state, lim, state.time_s - cand[0].time_s) is None
        ):
            peak = max(cand[1], offset)
            if state.time_s - cand[2] >= lim.clock_reanchor_s:
                self._clock_candidate = None
                self._best_offset_s = peak
                self.reanchored += 1
                return True
            self._clock_candidate = (state, peak, cand[2])
            return False
        self._clock_candidate = (state, offset, state.time_s)
        return False

    def _accept(self, state: VehicleState, rx_s: float) -> None:
        self._clock_candidate = None
        self.last = state
        self._last_rx_s = rx_s
        offset = state.time_s - rx_s
        if offset > self._best_offset_s:
            self._best_offset_s = offset

    def _reject(self, reason: str) -> str:
        self.rejected[reason] += 1
        return reason
