"""Differential flatness of a quadrotor reference: the attitude and body rates that fly it.

NED world, FRD body, Z-Y-X Euler angles (the MAVLink convention).
"""

from __future__ import annotations

import math

from ucfas_mav.core.frames import euler_zyx_to_quat, quat_rotate
from ucfas_mav.core.types import ReferenceSample, Vec3


def reference_attitude(reference: ReferenceSample, gravity_mps2: float) -> tuple[Vec3, Vec3]:
    """Attitude and body rates that fly ``reference`` exactly (differential flatness).

    The thrust axis b3 (FRD z, NED) is parallel to g e3 - a; roll and pitch follow from
    it and the reference yaw (Z-Y-X); p, q from the jerk (b3' = w x b3), r from the yaw rate.

    Returns:
        (roll, pitch, yaw) [rad] of FRD in NED, and (p, q, r) [rad/s] in FRD.

    Raises:
        ValueError: the reference asks for (near) free fall or an inverted vehicle.
    """
    ax, ay, az = reference.acceleration_ned_mps2
    fx, fy, fz = -ax, -ay, gravity_mps2 - az
    c = math.sqrt(fx * fx + fy * fy + fz * fz)
    if c < 1e-6 or fz <= 0.0:
        raise ValueError(f"reference acceleration {reference.acceleration_ned_mps2} needs no upright thrust")
    b3 = (fx / c, fy / c, fz / c)
    yaw = reference.yaw_rad
    cy, sy = math.cos(yaw), math.sin(yaw)
    vx = cy * b3[0] + sy * b3[1]
    vy = -sy * b3[0] + cy * b3[1]
    vz = b3[2]
    roll = math.asin(max(-1.0, min(1.0, -vy)))
    pitch = math.atan2(vx, vz)
    # b3' = (f' - (b3 . f') b3) / c with f' = -jerk
    jx, jy, jz = reference.jerk_ned_mps3
    dfx, dfy, dfz = -jx, -jy, -jz
    proj = b3[0] * dfx + b3[1] * dfy + b3[2] * dfz
    db3 = ((dfx - proj * b3[0]) / c, (dfy - proj * b3[1]) / c, (dfz - proj * b3[2]) / c)
    # h = R^T b3' = w x e3 = (q, -p, 0)
    w, x, y, z = euler_zyx_to_quat(roll, pitch, yaw)
    h = quat_rotate((w, -x, -y, -z), db3)  # R^T b3'

    q_rate = h[0]
    p_rate = -h[1]
    r_rate = (reference.yaw_rate_radps * math.cos(pitch) - q_rate * math.sin(roll)) / math.cos(roll)
    return (roll, pitch, yaw), (p_rate, q_rate, r_rate)
