"""Helpers shared by the baseline controllers: saturation with limit flags, finiteness checks."""

from __future__ import annotations

import math

from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.types import Command, Limit, ReferenceSample, Vec3

_TORQUE_FLAGS = (Limit.TORQUE_X, Limit.TORQUE_Y, Limit.TORQUE_Z)


def clamp_command(params: VehicleParams, thrust_n: float, torque_frd_nm: Vec3) -> tuple[Command, Limit]:
    """Clip thrust to [thrust_min_n, thrust_max_n], each torque to +-torque_max_nm; flag the clipping."""
    limits = Limit.NONE
    if thrust_n > params.thrust_max_n:
        thrust_n, limits = params.thrust_max_n, limits | Limit.THRUST_HIGH
    elif thrust_n < params.thrust_min_n:
        thrust_n, limits = params.thrust_min_n, limits | Limit.THRUST_LOW
    out = [0.0, 0.0, 0.0]
    for i in range(3):
        value, tmax = torque_frd_nm[i], params.torque_max_nm[i]
        if value > tmax:
            value, limits = tmax, limits | _TORQUE_FLAGS[i]
        elif value < -tmax:
            value, limits = -tmax, limits | _TORQUE_FLAGS[i]
        out[i] = value
    return Command(thrust_n, (out[0], out[1], out[2])), limits


def hover_thrust_n(params: VehicleParams) -> float:
    """The weight m g, inside the thrust limits (the fallback thrust) [N]."""
    return min(max(params.weight_n, max(params.thrust_min_n, 0.0)), params.thrust_max_n)


def reference_is_finite(r: ReferenceSample) -> bool:
    """True when every number of the reference sample is finite."""
    isf = math.isfinite
    vectors = (
        r.position_ned_m,
        r.velocity_ned_mps,
        r.acceleration_ned_mps2,
        r.jerk_ned_mps3,
        r.snap_ned_mps4,
    )
    return (
        isf(r.yaw_rad)
        and isf(r.yaw_rate_radps)
        and isf(r.yaw_accel_radps2)
        and all(isf(c) for v in vectors for c in v)
    )
