"""The flight plan: take off to the reference's start, fly it, hold, land.

One :class:`FlightPlan` is a sequence of trajectories in plan time (0 = the step the
vehicle was armed), each tagged with its :class:`~ucfas_mav.core.types.FlightPhase`:

1. ``TAKEOFF``: :class:`~ucfas_mav.reference.trajectories.Transition` from the vehicle's current
   position and yaw (at rest) to the reference's first sample, matching its velocity,
   acceleration, jerk, snap and yaw derivatives, so the reference starts on a C^4 join;
2. ``TRACK``: the reference itself;
3. ``HOLD``: a Transition from the reference's last sample to rest at the point it
   would reach braking gently, then hovering there for ``hold_s``;
4. ``LAND``: a rest-to-rest Transition straight down to the ground (the vehicle's
   starting altitude), then ``touchdown_s`` with the reference ``touchdown_depth_m``
   below the ground so the thrust drops and the vehicle settles; then disarm.

Durations grow with distance so no phase asks for more than about ``max_speed_mps``.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

from ucfas_mav.core.types import FlightPhase, ReferenceSample, Vec3
from ucfas_mav.reference.trajectories import Hover, Trajectory, Transition

#: Peak speed of a degree-9 rest-to-rest transition of length d over T is about 2.46 d / T.
_PEAK_SPEED_FACTOR = 2.46


@dataclass(frozen=True, slots=True)
class PlanOptions:
    """Knobs of the flight plan.

    Attributes:
        max_speed_mps: target peak speed of takeoff and landing transitions [m/s].
        min_transition_s: shortest takeoff / brake / landing transition [s].
        hold_s: hover time at the end point before landing [s].
        touchdown_s: time spent pressing onto the ground before disarming [s].
        touchdown_depth_m: how far below the ground the touchdown reference sits [m].
    """

    max_speed_mps: float = 1.5
    min_transition_s: float = 2.0
    hold_s: float = 1.0
    touchdown_s: float = 1.0
    touchdown_depth_m: float = 0.1

    def __post_init__(self) -> None:
        for name in ("max_speed_mps", "min_transition_s", "hold_s", "touchdown_s", "touchdown_depth_m"):
            v = getattr(self, name)
            if not math.isfinite(v) or v < 0 or (name in ("max_speed_mps", "min_transition_s") and v == 0):
                raise ValueError(f"plan option {name} must be a finite positive number, got {v}")


@dataclass(frozen=True, slots=True)
class PlanSegment:
    """One piece of the plan: ``trajectory`` flown from plan time ``start_s`` to ``end_s``."""

    phase: FlightPhase
    start_s: float
    end_s: float
    trajectory: Trajectory


def _transition_time(distance_m: float, opts: PlanOptions, extra_speed_mps: float = 0.0) -> float:
    t = _PEAK_SPEED_FACTOR * distance_m / opts.max_speed_mps + 2.0 * extra_speed_mps / opts.max_speed_mps
    return max(opts.min_transition_s, t)


class FlightPlan:
    """Takeoff, track, hold and land as one time-indexed reference.

    Args:
        reference: the trajectory to fly (its own time starts at 0).
        start_ned_m: the vehicle's position when the plan starts [m, NED].
        start_yaw_rad: its yaw then [rad].
        ground_down_m: NED z of the ground the vehicle lands on [m] (default: start z).
        options: durations and speeds.
    """

    def __init__(
        self,
        reference: Trajectory,
        start_ned_m: Vec3,
        start_yaw_rad: float = 0.0,
        *,
        ground_down_m: float | None = None,
        options: PlanOptions | None = None,
    ) -> None:
        opts = options or PlanOptions()
        self.options = opts
        self.reference = reference
        self.start_ned_m = start_ned_m
        self.ground_down_m = start_ned_m[2] if ground_down_m is None else float(ground_down_m)
        first = reference.sample(0.0)
        last = reference.sample(reference.duration_s)
        # Unwrap the vehicle's yaw to the nearest turn of the reference's start yaw.
        yaw0 = first.yaw_rad + math.remainder(start_yaw_rad - first.yaw_rad, 2.0 * math.pi)
        start = ReferenceSample(0.0, start_ned_m, yaw_rad=yaw0)
        takeoff_d = math.dist(start_ned_m, first.position_ned_m)
        v0 = math.hypot(*first.velocity_ned_mps)
        takeoff = Transition(start, first, _transition_time(takeoff_d, opts, v0))
        # Brake: stop where a constant deceleration from the end speed would stop.
        v_end = last.velocity_ned_mps
        speed = math.hypot(*v_end)
        brake_s = max(opts.min_transition_s, 3.0 * speed / opts.max_speed_mps)
        stop = tuple(p + 0.5 * v * brake_s for p, v in zip(last.position_ned_m, v_end))
        stop_yaw = last.yaw_rad + 0.5 * last.yaw_rate_radps * brake_s
        rest = ReferenceSample(0.0, stop, yaw_rad=stop_yaw)  # type: ignore[arg-type]
        brake = Transition(last, rest, brake_s)
        hold = Hover(stop, stop_yaw, opts.hold_s) if opts.hold_s > 0 else None
        ground = (stop[0], stop[1], self.ground_down_m)
        land_d = abs(self.ground_down_m - stop[2])
        land = Transition.rest_to_rest(stop, ground, _transition_time(land_d, opts), stop_yaw, stop_yaw)
        pieces: list[tuple[FlightPhase, Trajectory]] = [
            (FlightPhase.TAKEOFF, takeoff),
            (FlightPhase.TRACK, reference),
            (FlightPhase.HOLD, brake),
        ]
        if hold is not None:
            pieces.append((FlightPhase.HOLD, hold))
        pieces.append((FlightPhase.LAND, land))
        if opts.touchdown_s > 0:
            below = (ground[0], ground[1], ground[2] + opts.touchdown_depth_m)
            pieces.append(
                (
                    FlightPhase.LAND,
                    Transition.rest_to_rest(ground, below, opts.touchdown_s, stop_yaw, stop_yaw),
                )
            )
        segments: list[PlanSegment] = []
        t = 0.0
        for phase, traj in pieces:
            segments.append(PlanSegment(phase, t, t + traj.duration_s, traj))
            t += traj.duration_s
        self.segments: tuple[PlanSegment, ...] = tuple(segments)
        self._starts = [s.start_s for s in segments]
        self.duration_s = t
        self.track_start_s = segments[1].start_s
        self.track_end_s = segments[1].end_s

    def segment_index(self, t_s: float) -> int:
        """Index of the segment flown at plan time ``t_s`` (clamped to the first/last)."""
        return min(max(bisect.bisect_right(self._starts, t_s) - 1, 0), len(self.segments) - 1)

    def phase(self, t_s: float) -> FlightPhase:
        """The phase at plan time ``t_s``."""
        return self.segments[self.segment_index(t_s)].phase

    def sample(self, t_s: float, time_offset_s: float = 0.0) -> tuple[FlightPhase, ReferenceSample]:
        """Phase and reference at plan time ``t_s``; the sample's ``time_s`` is ``t_s + time_offset_s``.

        After the plan's end the last segment holds its end point at rest.
        """
        seg = self.segments[self.segment_index(t_s)]
        return seg.phase, retimed(seg.trajectory.sample(t_s - seg.start_s), t_s + time_offset_s)

    def describe(self) -> dict[str, object]:
        """JSON-safe description (for the log's metadata)."""
        return {
            "type": "flight_plan",
            "start_ned_m": list(self.start_ned_m),
            "ground_down_m": self.ground_down_m,
            "duration_s": self.duration_s,
            "track_start_s": self.track_start_s,
            "track_end_s": self.track_end_s,
            "segments": [
                {
                    "phase": s.phase.value,
                    "start_s": s.start_s,
                    "end_s": s.end_s,
                    "trajectory": s.trajectory.describe() if hasattr(s.trajectory, "describe") else None,
                }
                for s in self.segments
            ],
            "options": {k: getattr(self.options, k) for k in self.options.__dataclass_fields__},
        }


def retimed(s: ReferenceSample, time_s: float) -> ReferenceSample:
    """``s`` with its ``time_s`` replaced (the flight plan stamps samples with vehicle time)."""
    return ReferenceSample(
        time_s,
        s.position_ned_m,
        s.velocity_ned_mps,
        s.acceleration_ned_mps2,
        s.jerk_ned_mps3,
        s.snap_ned_mps4,
        s.yaw_rad,
        s.yaw_rate_radps,
        s.yaw_accel_radps2,
    )


def recovery_transition(
    state_position_ned_m: Vec3,
    state_velocity_ned_mps: Vec3,
    state_yaw_rad: float,
    target: ReferenceSample,
    duration_s: float,
) -> Transition:
    """A Transition from the vehicle's current position/velocity/yaw to ``target``.

    Used to rejoin the plan after the vehicle flew on its own for a while (failsafe,
    stale state): the reference starts where the vehicle is instead of jumping.
    """
    yaw0 = target.yaw_rad + math.remainder(state_yaw_rad - target.yaw_rad, 2.0 * math.pi)
    start = ReferenceSample(0.0, state_position_ned_m, state_velocity_ned_mps, yaw_rad=yaw0)
    return Transition(start, target, duration_s)
