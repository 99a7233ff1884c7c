"""Frame conversions: MAVLink NED/FRD, the paper's z-up model frame, Foxglove ENU/FLU.

The paper's model (eqs. a1-a3) has world z up and thrust along body +z. A rotation
by pi about x of both world and body frames maps MAVLink's NED/FRD onto it exactly::

    x_m = x_N,  y_m = -y_E,  z_m = -z_D          (velocities alike)
    phi_m = phi, theta_m = -theta, psi_m = -psi   (Z-Y-X Euler angles)
    p_m = p, q_m = -q, r_m = -r
    torque back to FRD: (tau_x, -tau_y, -tau_z); thrust magnitude unchanged

Quaternions are (w, x, y, z), Hamilton convention, rotating body vectors into the
world frame (v_world = q * v_body * q^-1).
"""

from __future__ import annotations

import math

from ucfas_mav.core.types import Vec3

Quat = tuple[float, float, float, float]

TWO_PI = 2.0 * math.pi


def wrap_pi(angle_rad: float) -> float:
    """Wrap an angle to [-pi, pi)."""
    return (angle_rad + math.pi) % TWO_PI - math.pi


# --- NED/FRD <-> paper model frame (world z up, body z along thrust) --------------


def ned_to_model(v_ned: Vec3) -> Vec3:
    """A world vector (position, velocity, ...) from NED to the paper's model frame."""
    return (v_ned[0], -v_ned[1], -v_ned[2])


model_to_ned = ned_to_model  # the map is its own inverse


def euler_ned_to_model(euler_rad: Vec3) -> Vec3:
    """Z-Y-X Euler angles of FRD in NED to those of the model body in the model world."""
    return (euler_rad[0], -euler_rad[1], -euler_rad[2])


euler_model_to_ned = euler_ned_to_model


def rates_frd_to_model(rates_frd: Vec3) -> Vec3:
    """Body rates from FRD to the model body frame."""
    return (rates_frd[0], -rates_frd[1], -rates_frd[2])


rates_model_to_frd = rates_frd_to_model
torque_model_to_frd = rates_frd_to_model
torque_frd_to_model = rates_frd_to_model


# --- quaternions and Euler angles --------------------------------------------------


def euler_zyx_to_quat(roll: float, pitch: float, yaw: float) -> Quat:
    """Quaternion of the Z-Y-X Euler angles (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quat_to_euler_zyx(q: Quat) -> Vec3:
    """Z-Y-X Euler angles (roll, pitch, yaw) of a unit quaternion; pitch in [-pi/2, pi/2]."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = 2.0 * (w * y - z * x)
    pitch = math.asin(max(-1.0, min(1.0, s)))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (roll, pitch, yaw)


def quat_multiply(a: Quat, b: Quat) -> Quat:
    """Hamilton product a * b."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


def quat_rotate(q: Quat, v: Vec3) -> Vec3:
    """Rotate v by q (body to world for an attitude quaternion)."""
    w, x, y, z = q
    vx, vy, vz = v
    # t = 2 q_vec x v ; v' = v + w t + q_vec x t
    tx = 2.0 * (y * vz - z * vy)
    ty = 2.0 * (z * vx - x * vz)
    tz = 2.0 * (x * vy - y * vx)
    return (
        vx + w * tx + (y * tz - z * ty),
        vy + w * ty + (z * tx - x * tz),
        vz + w * tz + (x * ty - y * tx),
    )


# --- Foxglove: ENU world, FLU body -------------------------------------------------

#: Quaternion taking NED-world vectors to ENU-world vectors (x_enu = y_ned, ...).
_Q_ENU_FROM_NED: Quat = (0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0)
#: Quaternion of the FLU body in the FRD body (pi about x).
_Q_FRD_FROM_FLU: Quat = (0.0, 1.0, 0.0, 0.0)


def ned_to_enu(v_ned: Vec3) -> Vec3:
    """A world vector from NED to ENU: (y_ned, x_ned, -z_ned)."""
    return (v_ned[1], v_ned[0], -v_ned[2])


def quat_frd_ned_to_flu_enu(q_frd_to_ned: Quat) -> Quat:
    """Attitude of the FLU body in ENU from the attitude of the FRD body in NED."""
    return quat_multiply(quat_multiply(_Q_ENU_FROM_NED, q_frd_to_ned), _Q_FRD_FROM_FLU)
