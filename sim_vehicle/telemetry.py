"""Telemetry of the bundled vehicle: message builders and the stream scheduler.

Every builder maps one :class:`TelemetrySnapshot` (the vehicle's state at one sim time)
to a pymavlink message object; :class:`StreamScheduler` decides which streams are due at
a sim time (integer microseconds, so lockstep runs are bit-for-bit repeatable).

Global position: the vehicle flies a flat earth around a fixed home, PX4 SITL's default
(Zurich): latitude 47.397742 deg, longitude 8.545594 deg, altitude 488.0 m AMSL. NED
offsets map to latitude/longitude with the WGS-84 equatorial radius 6378137 m
(lat = lat0 + north / R, lon = lon0 + east / (R cos lat0), alt = alt0 - down): exact at
home, good to millimetres within a few kilometres.

Default stream rates are PX4's onboard-link rates (``mavlink_main.cpp``, MAVLINK_MODE_ONBOARD)
where PX4 has the stream; GPS_RAW_INT (PX4: on every GPS update) is 10 Hz,
ACTUATOR_OUTPUT_STATUS 10 Hz. In lockstep ATTITUDE defaults to 250 Hz (its interval is the
control period). HEARTBEAT is 1 Hz of wall-clock time and is not scheduled here.

Ground truth (:func:`build_ground_truth_odometry`): the true state (never the published,
noisy one) as ODOMETRY (#331), 50 Hz by default, at the control period in lockstep. PX4
SITL streams its ground truth as HIL_STATE_QUATERNION (``src/modules/mavlink/streams/
HIL_STATE_QUATERNION.hpp``: the ``*_groundtruth`` topics) and ArduPilot SITL as SIMSTATE /
SIM_STATE, but all three carry position as latitude/longitude in 1e-7 deg (1.1 cm at
the equator) or float32 degrees (0.4 m at 47 deg), and HIL_STATE_QUATERNION velocity in
cm/s: too coarse to measure millimetre tracking. ODOMETRY carries float32 local NED
position (0.2 um at a few metres), the attitude quaternion, and body velocity and rates:
frame_id MAV_FRAME_LOCAL_NED, child_frame_id MAV_FRAME_BODY_FRD (velocity in FRD, as PX4's
own ODOMETRY stream sends it), covariances unknown (NaN), estimator_type UNKNOWN (it is no
estimator), quality 100. It comes only from the bundled vehicle; the bridge and the
analysis treat ODOMETRY as truth only when the vehicle is the bundled one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from sim_vehicle.mavlink_io import mavlink2
from ucfas_mav.core.frames import quat_rotate

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

HOME_LAT_DEG = 47.397742
HOME_LON_DEG = 8.545594
HOME_ALT_AMSL_M = 488.0
EARTH_RADIUS_M = 6378137.0
#: Earth magnetic field at home in NED [gauss] (approximate, WMM at Zurich).
MAG_FIELD_NED_GAUSS: Vec3 = (0.216, 0.014, 0.424)

M = mavlink2
MSG_ATTITUDE = M.MAVLINK_MSG_ID_ATTITUDE
MSG_ATTITUDE_QUATERNION = M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
MSG_LOCAL_POSITION_NED = M.MAVLINK_MSG_ID_LOCAL_POSITION_NED
MSG_HIGHRES_IMU = M.MAVLINK_MSG_ID_HIGHRES_IMU
MSG_SYS_STATUS = M.MAVLINK_MSG_ID_SYS_STATUS
MSG_EXTENDED_SYS_STATE = M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
MSG_GPS_RAW_INT = M.MAVLINK_MSG_ID_GPS_RAW_INT
MSG_GLOBAL_POSITION_INT = M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
MSG_HOME_POSITION = M.MAVLINK_MSG_ID_HOME_POSITION
MSG_ACTUATOR_OUTPUT_STATUS = M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS
MSG_ATTITUDE_TARGET = M.MAVLINK_MSG_ID_ATTITUDE_TARGET
MSG_BATTERY_STATUS = M.MAVLINK_MSG_ID_BATTERY_STATUS
MSG_HEARTBEAT = M.MAVLINK_MSG_ID_HEARTBEAT
MSG_ODOMETRY = M.MAVLINK_MSG_ID_ODOMETRY

#: Default stream intervals [us] (real-time mode; PX4 onboard link).
DEFAULT_INTERVALS_US: dict[int, int] = {
    MSG_SYS_STATUS: 200_000,  # 5 Hz
    MSG_BATTERY_STATUS: 2_000_000,  # 0.5 Hz
    MSG_EXTENDED_SYS_STATE: 200_000,  # 5 Hz
    MSG_HOME_POSITION: 2_000_000,  # 0.5 Hz
    MSG_GPS_RAW_INT: 100_000,  # 10 Hz
    MSG_GLOBAL_POSITION_INT: 20_000,  # 50 Hz
    MSG_HIGHRES_IMU: 20_000,  # 50 Hz
    MSG_ATTITUDE_QUATERNION: 20_000,  # 50 Hz
    MSG_ATTITUDE_TARGET: 100_000,  # 10 Hz
    MSG_ACTUATOR_OUTPUT_STATUS: 100_000,  # 10 Hz
    MSG_ATTITUDE: 10_000,  # 100 Hz
    MSG_LOCAL_POSITION_NED: 33_333,  # 30 Hz
    MSG_ODOMETRY: 20_000,  # 50 Hz: ground truth (lockstep: the control period)
}
#: The lockstep control period by default [us] (ATTITUDE at 250 Hz).
LOCKSTEP_ATTITUDE_INTERVAL_US = 4_000
#: Shortest stream interval accepted [us] (1 kHz; time_boot_ms must advance every period).
MIN_INTERVAL_US = 1_000
HEARTBEAT_INTERVAL_US = 1_000_000

# MAV_SYS_STATUS_SENSOR bits the simulated vehicle has (all present, enabled, healthy), the
# battery among them; MAV_SYS_STATUS_PREARM_CHECK is present and enabled always and healthy
# while arming would be accepted (PX4 reports its arming checks there: MAVSDK's
# ``health.is_armable`` and QGC's "ready to fly" read that health bit).
_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
)
_PREARM = M.MAV_SYS_STATUS_PREARM_CHECK
_IMU_FIELDS_UPDATED = 0x1FFF  # xacc .. temperature (HIGHRES_IMU_UPDATED_ALL without the id bit)


@dataclass(slots=True)
class TelemetrySnapshot:
    """The vehicle at one sim time, as telemetry reports it (SI, frames in the names).

    Attributes:
        time_us: sim time since boot [us].
        position_ned_m, velocity_ned_mps: published position [m] and velocity [m/s], NED.
        specific_force_frd_mps2: accelerometer reading R^T (a - g e_z) in FRD [m/s^2]
            ((0, 0, -g) at rest, level).
        quat_frd_to_ned: published attitude (w, x, y, z), FRD to NED.
        euler_rad: Z-Y-X roll, pitch, yaw of FRD relative to NED [rad].
        rates_frd_radps: published body rates (p, q, r) FRD [rad/s].
        armed: motors armed.
        landed_state: MAV_LANDED_STATE.
        motor_outputs: normalized rotor commands in [0, 1], one per rotor.
        target_quat: attitude setpoint (w, x, y, z) (the current attitude if none).
        target_rates_frd_radps: body-rate setpoint FRD [rad/s].
        target_thrust: normalized thrust setpoint [0, 1].
        target_type_mask: ATTITUDE_TARGET type_mask describing which fields are set.
        load_permille: main-loop load [d%] (0 in lockstep, which has no wall-clock budget).
        prearm_ok: arming would be accepted now (SYS_STATUS pre-arm-check health).
        battery_voltage_v, battery_current_a: pack terminal voltage [V] and current [A].
        battery_remaining: state of charge [0, 1]; battery_consumed_mah: charge drawn [mAh].
        truth: the true state (:class:`sim_vehicle.sensors.PlantState`) for the ground-truth
            stream; None: the published state is the truth (exact sensors).
    """

    time_us: int
    position_ned_m: Vec3
    velocity_ned_mps: Vec3
    specific_force_frd_mps2: Vec3
    quat_frd_to_ned: Quat
    euler_rad: Vec3
    rates_frd_radps: Vec3
    armed: bool
    landed_state: int
    motor_outputs: tuple[float, ...]
    target_quat: Quat
    target_rates_frd_radps: Vec3
    target_thrust: float
    target_type_mask: int
    load_permille: int = 0
    prearm_ok: bool = False
    battery_voltage_v: float = math.nan
    battery_current_a: float = math.nan
    battery_remaining: float = math.nan
    battery_consumed_mah: float = math.nan
    truth: Any = None


def ned_to_global(position_ned_m: Vec3) -> tuple[float, float, float]:
    """Flat-earth latitude [deg], longitude [deg] and altitude AMSL [m] of a NED offset from home."""
    n, e, d = position_ned_m
    lat = HOME_LAT_DEG + math.degrees(n / EARTH_RADIUS_M)
    lon = HOME_LON_DEG + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(HOME_LAT_DEG))))
    return lat, lon, HOME_ALT_AMSL_M - d


def _clamp_int(v: float, lo: int, hi: int) -> int:
    if not math.isfinite(v):
        return 0
    return max(lo, min(hi, round(v)))


def _heading_cdeg(yaw_rad: float) -> int:
    deg = math.degrees(yaw_rad) % 360.0
    c = round(deg * 100.0)
    return 0 if c >= 36000 else c


def _isa_pressure_hpa(alt_amsl_m: float) -> float:
    return 1013.25 * (1.0 - 2.25577e-5 * alt_amsl_m) ** 5.25588


# ------------------------------------------------------------------ builders
def build_attitude(s: TelemetrySnapshot) -> mavlink2.MAVLink_message:
    r, p, y = s.euler_rad
    wx, wy, wz = s.rates_frd_radps
    return M.MAVLink_attitude_message(s.time_us // 1000, r, p, y, wx, wy, wz)


def build_attitude_quaternion(s: TelemetrySnapshot) -> mavlink2.MAVLink_message:
    w, x, y, z = s.quat_frd_to_ned
    wx, wy, wz = s.rates_frd_radps
    return M.MAVLink_attitude_quaternion_message(s.time_us // 1000, w, x, y, z, wx, wy, wz, [0.0] * 4)


def build_local_position_ned(s: TelemetrySnapshot) -> mavlink2.MAVLink_message:
    x, y, z = s.position_ned_m
    vx, vy, vz = s.velocity_ned_mps
    return M.MAVLink_local_position_ned_message(s.time_us // 1000, x, y, z, vx, vy, vz)


def build_highres_imu(s: TelemetrySnapshot) -> mavlink2.MAVLink_message:
    f = s.specific_force_frd_mps2
    w, x, y, z = s.quat_frd_to_ned
    mag = quat_rotate((w, -x, -y, -z), MAG_FIELD_NED_GAUSS)  # R^T m: NED field seen in FRD
    alt = HOME_ALT_AMSL_M - s.position_ned_m[2]
    p, q, r = s.rates_frd_radps
    return M.MAVLink_highres_imu_message(
        s.time_us,
        f[0],
        f[1],
        f[2],
        p,
        q,
        r,
        mag[0],
        mag[1],
        mag[2],
        _isa_pressure_hpa(alt),
        0.0,
        alt,
        15.0 - 0.0065 * alt,
        _IMU_FIELDS_UPDATED,
        0,
    )


def build_sys_status(s: TelemetrySnapshot) -> mavlink2.MAVLink_message:
    """SYS_STATUS: sensors, pre-arm check, load, battery (voltage mV, current cA, remaining %;
    MAVLink's "not sent" values 65535 / -1 / -1 where the battery reads non-finite)."""
    health = _SENSORS | (_PREARM if s.prearm_ok else 0)
    v = s.battery_voltage_v
    return M.MAVLink_sys_status_message(
        _SENSORS | _PREARM,
        _SENSORS | _PREARM,
        health,
        max(0, min(1000, s.load_permille)),
        _clamp_int(v * 1000.0, 0, 0xFFFE) if math.isfinite(v) else 0xFFFF,
        _clamp_int(s.battery_current_a * 100.0, 0, 32767) if math.isfinite(s.battery_current_a) else -1,
        _clamp_int(s.battery_remaining * 100.0, 0, 100) if math.isfinite(s.battery_remaining) else -1,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
        0,
    )


def _charge_state(remaining: float) -> int:
    """PX4's battery warning levels at its defaults BAT_LOW_THR 0.15, BAT_CRIT_THR 0.07,
    BAT_EMERGEN_THR 0.05 (``battery.cpp`` ``determineWarning``)."""
    if not math.isfinite(remaining):
        return M.MAV_BATTERY_CHARGE_STATE_UNDEFINED
    if remaining < 0.05:
        return M.MAV_BATTERY_CHARGE_STATE_EMERGENCY
    if remaining < 0.07:
        return M.MAV_BATTERY_CHARGE_STATE_CRITICAL
    if remaining < 0.15:
        return M.MAV_BATTERY_CHARGE_STATE_LOW
    return M.MAV_BATTERY_CHARGE_STATE_OK


def build_battery_status(s: TelemetrySnapshot) -> mavlink2.MAVLink_message:
    """BATTERY_STATUS as PX4's stream sends a battery without cell voltages (``BATTERY_STATUS.hpp``):
    id 0, function ALL, type LIPO, the total voltage in voltages[0] (others UINT16_MAX,
    extension cells 0), current cA, consumed mAh, remaining %, temperature unknown (INT16_MAX)."""
    cells = [0xFFFF] * 10
    v = s.battery_voltage_v
    cells[0] = _clamp_int(v * 1000.0, 0, 0xFFFE) if math.isfinite(v) else 0xFFFF
    return M.MAVLink_battery_status_message(
        0,
        M.MAV_BATTERY_FUNCTION_ALL,
        M.MAV_BATTERY_TYPE_LIPO,
        32767,
        cells,
        _clamp_int(s.battery_current_a * 100.0, 0, 32767) if math.isfinite(s.battery_current_a) else -1,
        _clamp_int(s.battery_consumed_mah, 0, 2**31 - 1) if math.isfinite(s.battery_consumed_mah) else -1,
        -1,
        _clamp_int(s.battery_remaining * 100.0, 0, 100) if math.isfinite(s.battery_remaining) else -1,
        0,
        _charge_state(s.battery_remaining),
        [0, 0, 0, 0],
        M.MAV_BATTERY_MODE_UNKNOWN,
        0,
    )


def build_extended_sys_state(s: TelemetrySnapshot) -> mavlink2.MAVLink_message:
    return M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, s.landed_state)


def build_gps_raw_int(s: TelemetrySnapshot) -> mavlink2.MAVLink_message:
    lat, lon, alt = ned_to_global(s.position_ned_m)
    vn, ve, _ = s.velocity_ned_mps
    ground_speed = math.hypot(vn, ve)
    cog = _heading_cdeg(math.atan2(ve, vn)) if ground_speed > 0.1 else 0xFFFF
    return M.MAVLink_gps_raw_int_message(
        s.time_us,
        M.GPS_FIX_TYPE_3D_FIX,
        _clamp_int(lat * 1e7, -900_000_000, 900_000_000),
        _clamp_int(lon * 1e7, -1_800_000_000, 1_800_000_000),
        _clamp_int(alt * 1000.0, -(2**31), 2**31 - 1),
        80,
        120,
        _clamp_int(ground_speed * 100.0, 0, 0xFFFE),
        cog,
        12,
        _clamp_int(alt * 1000.0, -(2**31), 2**31 - 1),
        300,
        500,
        100,
        0,
        0,
    )


def build_global_position_int(s: TelemetrySnapshot) -> mavlink2.MAVLink_message:
    lat, lon, alt = ned_to_global(s.position_ned_m)
    vx, vy, vz = s.velocity_ned_mps
    i16 = 32767
    return M.MAVLink_global_position_int_message(
        s.time_us // 1000,
        _clamp_int(lat * 1e7, -900_000_000, 900_000_000),
        _clamp_int(lon * 1e7, -1_800_000_000, 1_800_000_000),
        _clamp_int(alt * 1000.0, -(2**31), 2**31 - 1),
        _clamp_int(-s.position_ned_m[2] * 1000.0, -(2**31), 2**31 - 1),
        _clamp_int(vx * 100.0, -i16, i16),
        _clamp_int(vy * 100.0, -i16, i16),
        _clamp_int(vz * 100.0, -i16, i16),
        _heading_cdeg(s.euler_rad[2]),
    )


def build_home_position(s: TelemetrySnapshot) -> mavlink2.MAVLink_message:
    return M.MAVLink_home_position_message(
        round(HOME_LAT_DEG * 1e7),
        round(HOME_LON_DEG * 1e7),
        round(HOME_ALT_AMSL_M * 1000),
        0.0,
        0.0,
        0.0,
        [1.0, 0.0, 0.0, 0.0],
        0.0,
        0.0,
        0.0,
        s.time_us,
    )


def build_actuator_output_status(s: TelemetrySnapshot) -> mavlink2.MAVLink_message:
    outputs = [float(v) for v in s.motor_outputs[:32]]
    active = len(outputs)
    outputs.extend([0.0] * (32 - active))
    return M.MAVLink_actuator_output_status_message(s.time_us, active, outputs)


def build_attitude_target(s: TelemetrySnapshot) -> mavlink2.MAVLink_message:
    w, x, y, z = s.target_quat
    p, q, r = s.target_rates_frd_radps
    return M.MAVLink_attitude_target_message(
        s.time_us // 1000,
        s.target_type_mask,
        [w, x, y, z],
        p,
        q,
        r,
        s.target_thrust,
    )


_NAN_COVARIANCE = [math.nan] + [0.0] * 20


def build_ground_truth_odometry(s: TelemetrySnapshot) -> mavlink2.MAVLink_message:
    """ODOMETRY of the true state (see the module docstring): position NED [m], attitude,
    velocity and rates in FRD [m/s, rad/s]."""
    t = s.truth
    if t is None:
        pos, vel, q, rates = s.position_ned_m, s.velocity_ned_mps, s.quat_frd_to_ned, s.rates_frd_radps
    else:
        pos, vel, q, rates = t.position_ned_m, t.velocity_ned_mps, t.quat_frd_to_ned, t.rates_frd_radps
    w, x, y, z = q
    vb = quat_rotate((w, -x, -y, -z), vel)
    return M.MAVLink_odometry_message(
        s.time_us,
        M.MAV_FRAME_LOCAL_NED,
        M.MAV_FRAME_BODY_FRD,
        pos[0],
        pos[1],
        pos[2],
        [w, x, y, z],
        vb[0],
        vb[1],
        vb[2],
        rates[0],
        rates[1],
        rates[2],
        _NAN_COVARIANCE,
        _NAN_COVARIANCE,
        0,
        M.MAV_ESTIMATOR_TYPE_UNKNOWN,
        100,
    )


BUILDERS = {
    MSG_ATTITUDE: build_attitude,
    MSG_ATTITUDE_QUATERNION: build_attitude_quaternion,
    MSG_LOCAL_POSITION_NED: build_local_position_ned,
    MSG_HIGHRES_IMU: build_highres_imu,
    MSG_SYS_STATUS: build_sys_status,
    MSG_BATTERY_STATUS: build_battery_status,
    MSG_EXTENDED_SYS_STATE: build_extended_sys_state,
    MSG_GPS_RAW_INT: build_gps_raw_int,
    MSG_GLOBAL_POSITION_INT: build_global_position_int,
    MSG_HOME_POSITION: build_home_position,
    MSG_ACTUATOR_OUTPUT_STATUS: build_actuator_output_status,
    MSG_ATTITUDE_TARGET: build_attitude_target,
    MSG_ODOMETRY: build_ground_truth_odometry,
}


class StreamScheduler:
    """Which telemetry streams are due at a sim time.

    Intervals are integer microseconds; -1 means disabled. A stream fires at the first
    check at or after its due time; the next due time advances by the interval (and
    restarts from now if the checks fell behind), so the average rate is exact when
    checks are frequent and no burst follows a gap.

    Args:
        defaults: default interval per message id [us] (-1 = off by default).
    """

    def __init__(self, defaults: dict[int, int]) -> None:
        self.defaults = dict(defaults)
        self.intervals_us: dict[int, int] = dict(defaults)
        self.next_due_us: dict[int, int] = dict.fromkeys(defaults, 0)

    def interval_us(self, msg_id: int) -> int | None:
        """Current interval [us], -1 if disabled, None if the stream does not exist."""
        return self.intervals_us.get(msg_id)

    def set_interval_us(self, msg_id: int, interval_us: int, now_us: int) -> None:
        """Set a stream's interval: > 0 interval, 0 default, -1 disable. Fires at ``now_us`` next."""
        if interval_us == 0:
            interval_us = self.defaults[msg_id]
        self.intervals_us[msg_id] = interval_us
        self.next_due_us[msg_id] = now_us

    def due(self, now_us: int) -> list[int]:
        """Message ids due at ``now_us``, in a fixed order; marks them sent."""
        out: list[int] = []
        nd = self.next_due_us
        for mid, iv in self.intervals_us.items():
            if iv <= 0:
                continue
            t = nd[mid]
            if now_us >= t:
                out.append(mid)
                t += iv
                nd[mid] = t if t > now_us else now_us + iv
        return out

    def next_due_after(self, now_us: int) -> int:
        """Earliest due time of any enabled stream (>= now_us), or now + 1 s if none."""
        best = now_us + 1_000_000
        for mid, iv in self.intervals_us.items():
            if iv > 0:
                t = self.next_due_us[mid]
                best = min(best, max(t, now_us))
        return best
