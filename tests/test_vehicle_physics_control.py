"""Flight-control cascade: geometry helpers, rate step response, attitude signs, position hold,
takeoff and landing in the Plant, guards against bad input."""

from __future__ import annotations

import math
import random
from types import SimpleNamespace

import pytest

from sim_vehicle.config import VehicleConfig
from sim_vehicle.plant import Plant
from ucfas_mav.control.px4_cascade import (
    AttitudeController,
    AttitudeGains,
    FlightController,
    PositionController,
    PositionSetpoint,
    RateController,
    RateGains,
    body_z_to_attitude,
    quat_dcm_z,
    quat_from_dcm_columns,
    quat_from_two_vectors,
    quat_mul,
)
from ucfas_mav.core.frames import euler_zyx_to_quat, quat_rotate, quat_to_euler_zyx

CFG = VehicleConfig()
DT_CTRL = 0.004
SUB = 4


def _rand_quat(rng: random.Random) -> tuple[float, float, float, float]:
    q = [rng.gauss(0, 1) for _ in range(4)]
    n = math.sqrt(sum(v * v for v in q))
    return tuple(v / n for v in q)  # type: ignore[return-value]


def test_quaternion_helpers() -> None:
    rng = random.Random(2)
    for _ in range(200):
        q = _rand_quat(rng)
        cols = [quat_rotate(q, e) for e in ((1.0, 0, 0), (0, 1.0, 0), (0, 0, 1.0))]
        q2 = quat_from_dcm_columns(*cols)
        assert min(sum(abs(a - b) for a, b in zip(q, q2)), sum(abs(a + b) for a, b in zip(q, q2))) < 1e-12
        assert quat_dcm_z(q) == pytest.approx(cols[2], abs=1e-12)
        v1 = tuple(rng.gauss(0, 1) for _ in range(3))
        v2 = tuple(rng.gauss(0, 1) for _ in range(3))
        r = quat_from_two_vectors(v1, v2)
        n1 = math.sqrt(sum(a * a for a in v1))
        n2 = math.sqrt(sum(a * a for a in v2))
        u1, u2 = tuple(a / n1 for a in v1), tuple(a / n2 for a in v2)
        assert quat_rotate(r, u1) == pytest.approx(u2, abs=1e-12)
    # Opposite vectors: a half turn about an orthogonal axis.
    r = quat_from_two_vectors((0.0, 0.0, 1.0), (0.0, 0.0, -1.0))
    assert quat_rotate(r, (0.0, 0.0, 1.0)) == pytest.approx((0.0, 0.0, -1.0), abs=1e-12)


def test_body_z_to_attitude_gives_the_axis_and_the_yaw() -> None:
    rng = random.Random(4)
    for _ in range(200):
        tilt = rng.uniform(0.0, 1.2)
        az = rng.uniform(-math.pi, math.pi)
        bz = (math.sin(tilt) * math.cos(az), math.sin(tilt) * math.sin(az), math.cos(tilt))
        yaw = rng.uniform(-math.pi, math.pi)
        q = body_z_to_attitude(bz, yaw)
        assert quat_dcm_z(q) == pytest.approx(bz, abs=1e-12)
        assert quat_to_euler_zyx(q)[2] == pytest.approx(yaw, abs=1e-9)
    # Level: the Z-Y-X Euler quaternion of the yaw.
    q = body_z_to_attitude((0.0, 0.0, 1.0), 0.8)
    assert q == pytest.approx(euler_zyx_to_quat(0.0, 0.0, 0.8), abs=1e-12)


def _airborne_plant(z: float = -10.0) -> Plant:
    p = Plant(CFG)
    p.reset((0.0, 0.0, z))
    return p


def test_rate_step_response_is_first_order_with_the_designed_bandwidth() -> None:
    bw = 20.0
    gains = RateGains(p=(bw, bw, bw), i=(0.0, 0.0, 0.0), gyroscopic_compensation=True)
    rc = RateController.for_vehicle(CFG, gains)
    p = _airborne_plant()
    dt = 0.001
    sp = (1.0, -0.5, 0.3)
    hist = []
    for _ in range(300):
        tq = rc.compute(sp, p.rates_frd_radps, dt)
        p.step(dt, CFG.weight_n, tq)
        hist.append(p.rates_frd_radps)
    # 63 % of the step at t = 1 / bandwidth, settled after 6 time constants.
    k = round(1.0 / bw / dt) - 1
    for axis in range(3):
        assert hist[k][axis] / sp[axis] == pytest.approx(1.0 - math.exp(-1.0), abs=0.03)
        assert hist[-1][axis] == pytest.approx(sp[axis], rel=0.01)
    assert not any(rc.saturated)


def test_rate_integrator_removes_a_steady_disturbance_and_does_not_wind_up() -> None:
    rc = RateController((0.002, 0.002, 0.004), (0.1, 0.1, 0.05), RateGains())
    j, w, dist, dt = 0.002, 0.0, 0.01, 0.001  # constant disturbance torque on x
    for _ in range(8000):
        tq = rc.compute((0.5, 0.0, 0.0), (w, 0.0, 0.0), dt)[0]
        w += dt * (tq + dist) / j
    assert w == pytest.approx(0.5, abs=1e-3)
    # Saturated for a long time against an unreachable setpoint: the integrator stays bounded
    # and the output recovers immediately when the setpoint becomes reachable.
    rc.reset()
    for _ in range(5000):
        rc.compute((100.0, 0.0, 0.0), (0.0, 0.0, 0.0), dt)
    assert rc.saturated[0]
    assert abs(rc.integral_radps2[0]) <= rc.gains.integrator_limit_radps2[0]
    tq = rc.compute((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), dt)
    assert abs(tq[0]) < 0.1


def test_one_period_gains_invert_the_bridge_rate_prediction() -> None:
    """w_sp = w + dt J^-1 (tau - w x J w) -> the deadbeat rate controller returns tau."""
    jx, jy, jz = CFG.inertia_kgm2
    dt = 0.004
    rc = RateController.for_vehicle(CFG, RateGains.one_period(dt))
    rng = random.Random(6)
    for _ in range(100):
        w = tuple(rng.uniform(-3, 3) for _ in range(3))
        tau = tuple(rng.uniform(-0.05, 0.05) for _ in range(3))
        gyro = ((jz - jy) * w[1] * w[2], (jx - jz) * w[0] * w[2], (jy - jx) * w[0] * w[1])
        w_sp = tuple(w[k] + dt * (tau[k] - gyro[k]) / j for k, j in enumerate((jx, jy, jz)))
        assert rc.compute(w_sp, w, dt) == pytest.approx(tau, abs=1e-12)
    # In the plant, one control period with that torque lands on the predicted rates.
    p = _airborne_plant()
    w_sp = (0.1, -0.1, 0.05)
    tq = rc.compute(w_sp, p.rates_frd_radps, dt)
    assert p.saturation == 0
    for _ in range(SUB):
        p.step(dt / SUB, CFG.weight_n, tq)
    assert p.saturation == 0
    # Up to the change of the gyroscopic term over the period (rates start at zero).
    assert p.rates_frd_radps == pytest.approx(w_sp, abs=1e-5)


def test_attitude_controller_signs_and_yaw_weight() -> None:
    ac = AttitudeController(AttitudeGains(p=(5.0, 5.0, 2.8), yaw_weight=0.4))
    q = euler_zyx_to_quat(0.0, 0.0, 0.3)
    # Small roll/pitch errors: rate = P * error about the same body axis.
    r = ac.compute(euler_zyx_to_quat(0.02, 0.0, 0.3), q)
    assert r == pytest.approx((5.0 * 0.02, 0.0, 0.0), rel=1e-3, abs=1e-6)
    r = ac.compute(euler_zyx_to_quat(0.0, -0.03, 0.3), q)
    assert r == pytest.approx((0.0, -5.0 * 0.03, 0.0), rel=1e-3, abs=1e-6)
    # Pure yaw error: yaw only, at the yaw weight, P divided by it (PX4: 2 sin(w a / 2) P / w).
    r = ac.compute(euler_zyx_to_quat(0.0, 0.0, 0.3 + 0.5), q)
    assert r[0] == pytest.approx(0.0, abs=1e-12) and r[1] == pytest.approx(0.0, abs=1e-12)
    assert r[2] == pytest.approx(2.0 * math.sin(0.4 * 0.5 / 2) * 2.8 / 0.4, rel=1e-9)
    # Yaw-rate feed-forward about world z appears in body axes.
    qt = euler_zyx_to_quat(0.3, 0.0, 0.0)
    r = ac.compute(qt, qt, 1.0)
    assert r == pytest.approx((0.0, math.sin(0.3), math.cos(0.3)), abs=1e-12)
    # Limits.
    r = ac.compute(euler_zyx_to_quat(0.0, 0.0, 3.0), euler_zyx_to_quat(0.0, 0.0, 0.0), 50.0)
    assert abs(r[2]) <= ac.gains.rate_limit_radps[2] + 1e-12
    # Upside-down setpoint: finite rates.
    r = ac.compute(quat_mul(euler_zyx_to_quat(math.pi, 0.0, 0.0), q), q)
    assert all(math.isfinite(v) for v in r) and max(abs(v) for v in r) > 0.5


@pytest.mark.parametrize("yaw_weight", [0.1, 0.4, 1.0])
def test_attitude_yaw_gain_is_the_configured_gain_px4_semantics(yaw_weight: float) -> None:
    """PX4 setProportionalGain divides MC_YAW_P by MC_YAW_WEIGHT: d(yaw rate sp)/d(yaw error) = p[2]."""
    k_yaw = 2.8
    ac = AttitudeController(AttitudeGains(p=(5.0, 5.0, k_yaw), yaw_weight=yaw_weight))
    h = 1e-6
    for roll, pitch, yaw in ((0.0, 0.0, 0.3), (0.0, 0.0, -2.9), (0.2, -0.15, 1.1)):
        q = euler_zyx_to_quat(roll, pitch, yaw)
        # Pure yaw error: the setpoint is the attitude turned about its own body z axis (same
        # thrust axis), by +-h; central difference of the body-rate setpoint.
        rp = ac.compute(quat_mul(q, (math.cos(h / 2), 0.0, 0.0, math.sin(h / 2))), q)
        rm = ac.compute(quat_mul(q, (math.cos(h / 2), 0.0, 0.0, -math.sin(h / 2))), q)
        slope = [(a - b) / (2.0 * h) for a, b in zip(rp, rm)]
        assert slope == pytest.approx([0.0, 0.0, k_yaw], rel=1e-6, abs=1e-6)
        # Finite error a: exactly 2 sin(w a / 2) p / w about body z (PX4's update()).
        a = 0.5
        r = ac.compute(quat_mul(q, (math.cos(a / 2), 0.0, 0.0, math.sin(a / 2))), q)
        assert r == pytest.approx((0.0, 0.0, 2.0 * math.sin(yaw_weight * a / 2) * k_yaw / yaw_weight),
                                  rel=1e-9, abs=1e-9)
    # Replacing the gains re-applies the compensation; weight 0 (PX4: no division) drops yaw.
    q = euler_zyx_to_quat(0.0, 0.0, 0.3)
    qd = euler_zyx_to_quat(0.0, 0.0, 0.3 + h)
    ac.gains = AttitudeGains(p=(5.0, 5.0, 1.5), yaw_weight=0.25)
    assert ac.compute(qd, q)[2] / h == pytest.approx(1.5, rel=1e-6)
    ac.gains = AttitudeGains(p=(5.0, 5.0, 1.5), yaw_weight=0.0)
    assert ac.compute(qd, q) == pytest.approx((0.0, 0.0, 0.0), abs=1e-15)
    with pytest.raises(ValueError, match="yaw_weight"):
        ac.gains = AttitudeGains(yaw_weight=1.5)


def test_vehicle_yaw_loop_closes_to_the_documented_poles() -> None:
    """The vehicle's own cascade, linearised yaw at hover: s^2 + 8 s + 22.4 (module docstring).

    Measured on FlightController.attitude_control (yaw torque / Jz per yaw error and per yaw
    rate, first step with a negligible dt so the rate integrator does not contribute).
    """
    h, dt = 1e-6, 1e-9
    jz = CFG.inertia_kgm2[2]

    def yaw_accel(yaw_err: float, yaw_rate: float) -> float:
        fc = FlightController(CFG)
        st = SimpleNamespace(position_ned_m=(0.0, 0.0, -2.0), velocity_ned_mps=(0.0, 0.0, 0.0),
                             quat_frd_to_ned=(1.0, 0.0, 0.0, 0.0), rates_frd_radps=(0.0, 0.0, yaw_rate))
        out = fc.attitude_control(dt, st, euler_zyx_to_quat(0.0, 0.0, yaw_err), CFG.weight_n)
        return out.torque_frd_nm[2] / jz

    k_e = (yaw_accel(h, 0.0) - yaw_accel(-h, 0.0)) / (2 * h)
    k_w = (yaw_accel(0.0, h) - yaw_accel(0.0, -h)) / (2 * h)
    # psi'' = k_e psi_err + k_w psi'  with psi_err = psi_sp - psi  ->  s^2 - k_w s + k_e.
    assert (-k_w, k_e) == pytest.approx((8.0, 22.4), rel=1e-5)


@pytest.mark.parametrize("decouple", [True, False])
def test_acceleration_setpoint_to_thrust_vector(decouple: bool) -> None:
    """The vertical demand is met exactly; horizontal exactly when coupled (PX4 decoupled: x (g - a_z)/g)."""
    from ucfas_mav.control.px4_cascade import PositionGains

    gains = PositionGains(vel_i_xy=0.0, vel_i_z=0.0, vel_d_xy=0.0, decouple_horizontal_vertical=decouple)
    pc = PositionController.for_vehicle(CFG, gains)
    acc = (0.8, -0.5, -1.5)  # NED acceleration feed-forward, climbing
    sp = PositionSetpoint((0.0, 0.0, -1.0), acceleration_ned_mps2=acc)
    out = pc.compute(0.004, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), sp, acceleration_ned_mps2=(0.0, 0.0, 0.0))
    assert out.acceleration_sp_ned_mps2 == pytest.approx(acc, abs=1e-12)
    # What the vehicle would accelerate at with this attitude and thrust.
    f = quat_rotate(out.quat_frd_to_ned, (0.0, 0.0, -out.thrust_n))
    a = (f[0] / CFG.mass_kg, f[1] / CFG.mass_kg, f[2] / CFG.mass_kg + CFG.gravity_mps2)
    assert a[2] == pytest.approx(acc[2], abs=1e-12)
    k = 1.0 if not decouple else (CFG.gravity_mps2 - acc[2]) / CFG.gravity_mps2
    assert a[:2] == pytest.approx((k * acc[0], k * acc[1]), abs=1e-12)


def test_attitude_loop_is_critically_damped_at_10_radps() -> None:
    """Rate P 20 and attitude P 5 close s^2 + 20 s + 100: a double pole at -10 rad/s."""
    gains = RateGains(p=(20.0, 20.0, 8.0), i=(0.0, 0.0, 0.0), gyroscopic_compensation=True)
    fc = FlightController(CFG)
    fc.rate = RateController.for_vehicle(CFG, gains)
    p = _airborne_plant()
    dt = 0.001
    step = 0.1
    q_sp = euler_zyx_to_quat(step, 0.0, 0.0)
    for k in range(1, 801):
        out = fc.attitude_control(dt, p.state(), q_sp, CFG.weight_n)
        p.step(dt, CFG.weight_n, out.torque_frd_nm)
        if k % 50 == 0:
            t = k * dt
            expected = step * (1.0 - (1.0 + 10.0 * t) * math.exp(-10.0 * t))
            assert p.euler_rad[0] == pytest.approx(expected, abs=0.02 * step)


def test_vertical_loop_is_critically_damped_at_2_radps() -> None:
    """Position P 1 and velocity P 4 (no I) close s^2 + 4 s + 4 on z: a double pole at -2 rad/s."""
    from ucfas_mav.control.px4_cascade import PositionGains

    gains = PositionGains(vel_i_xy=0.0, vel_i_z=0.0)
    fc = FlightController(CFG)
    fc.position = PositionController.for_vehicle(CFG, gains)
    p = _airborne_plant(-2.0)
    step = 0.2
    sp = PositionSetpoint((0.0, 0.0, -2.0 - step))
    dt = 0.001
    for k in range(1, 4001):
        s = p.state()
        out = fc.position_control(dt, s, sp, s.acceleration_ned_mps2)
        p.step(dt, out.thrust_n, out.torque_frd_nm)
        if k % 250 == 0:
            t = k * dt
            expected = -2.0 - step * (1.0 - (1.0 + 2.0 * t) * math.exp(-2.0 * t))
            assert p.position_ned_m[2] == pytest.approx(expected, abs=1e-3 * step)


def _fly(p: Plant, fc: FlightController, sp: PositionSetpoint, seconds: float,
         trace: list | None = None) -> None:
    for _ in range(round(seconds / DT_CTRL)):
        s = p.measured()
        out = fc.position_control(DT_CTRL, s, sp, s.acceleration_ned_mps2)
        for _ in range(SUB):
            p.step(DT_CTRL / SUB, out.thrust_n, out.torque_frd_nm)
        if trace is not None:
            trace.append(p.state())


def test_position_hold_from_an_offset_converges() -> None:
    p = Plant(CFG)
    p.reset((0.0, 0.0, -2.0), 0.0)
    fc = FlightController(CFG)
    sp = PositionSetpoint((1.0, -1.0, -3.0), yaw_rad=0.8)
    trace: list = []
    _fly(p, fc, sp, 15.0, trace)
    assert p.position_ned_m == pytest.approx((1.0, -1.0, -3.0), abs=0.01)
    assert p.velocity_ned_mps == pytest.approx((0.0, 0.0, 0.0), abs=0.01)
    assert p.euler_rad == pytest.approx((0.0, 0.0, 0.8), abs=0.005)
    # Well behaved on the way: bounded overshoot, tilt within the limit, never near the ground.
    assert max(s.position_ned_m[0] for s in trace) < 1.2
    assert max(math.hypot(s.euler_rad[0], s.euler_rad[1]) for s in trace) < fc.gains.position.tilt_max_rad
    assert max(s.position_ned_m[2] for s in trace) < -1.5


def test_takeoff_and_land() -> None:
    p = Plant(CFG)
    p.reset((2.0, 1.0, 0.0), 0.5)
    fc = FlightController(CFG)
    assert p.on_ground
    trace: list = []
    _fly(p, fc, PositionSetpoint((2.0, 1.0, -2.5), yaw_rad=0.5), 8.0, trace)
    assert not p.on_ground
    assert p.position_ned_m == pytest.approx((2.0, 1.0, -2.5), abs=0.03)
    assert min(s.position_ned_m[2] for s in trace) > -2.5 - 0.25  # overshoot < 10 %
    # Land: hold xy, descend at 0.7 m/s until on the ground.
    land = PositionSetpoint((2.0, 1.0, 0.0), (0.0, 0.0, 0.7), yaw_rad=0.5, control_z_position=False)
    trace = []
    _fly(p, fc, land, 8.0, trace)
    assert p.on_ground
    assert p.position_ned_m == pytest.approx((2.0, 1.0, 0.0), abs=0.03)
    # Touchdown at the commanded descent speed (last sample more than 1 cm up), then it stays
    # down: no hop higher than 1 mm (thrust just above the weight at contact may lift it by
    # nanometres until the controller has cut it).
    last_up = max(i for i, s in enumerate(trace) if s.position_ned_m[2] < -0.01)
    assert trace[last_up].velocity_ned_mps[2] == pytest.approx(0.7, abs=0.1)
    assert all(s.position_ned_m[2] <= 0.0 for s in trace)
    assert all(s.position_ned_m[2] > -1e-3 for s in trace[last_up + 5:])
    assert all(s.on_ground for s in trace[last_up + 50:])


def test_position_hold_in_wind_with_the_realistic_profile() -> None:
    cfg = VehicleConfig.profile("realistic")
    p = Plant(cfg, seed=3)
    p.reset((0.0, 0.0, -2.0))
    fc = FlightController(cfg)
    sp = PositionSetpoint((0.0, 0.0, -2.0))
    trace: list = []
    _fly(p, fc, sp, 30.0, trace)
    late = trace[len(trace) // 2:]
    err = max(math.dist(s.position_ned_m, (0.0, 0.0, -2.0)) for s in late)
    assert err < 0.3
    assert all(s.is_finite() for s in trace)


def test_guards_against_non_finite_input() -> None:
    rc = RateController.for_vehicle(CFG)
    assert rc.compute((math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), 0.004) == (0.0, 0.0, 0.0)
    assert rc.compute((0.0, 0.0, 0.0), (0.0, math.inf, 0.0), 0.004) == (0.0, 0.0, 0.0)
    assert rc.compute((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0) == (0.0, 0.0, 0.0)
    assert rc.nonfinite_inputs == 3
    ac = AttitudeController()
    assert ac.compute((math.nan, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)) == (0.0, 0.0, 0.0)
    assert ac.compute((0.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0)) == pytest.approx((0.0, 0.0, 0.0))
    pc = PositionController.for_vehicle(CFG)
    out = pc.compute(0.004, (math.nan, 0.0, 0.0), (0.0, 0.0, 0.0), PositionSetpoint((0.0, 0.0, -1.0)),
                     yaw_now_rad=0.4)
    assert out.thrust_n == pytest.approx(CFG.weight_n)
    assert quat_to_euler_zyx(out.quat_frd_to_ned) == pytest.approx((0.0, 0.0, 0.4), abs=1e-12)
    # A setpoint far away: velocity, tilt and thrust stay within their limits.
    out = pc.compute(0.004, (0.0, 0.0, -1.0), (0.0, 0.0, 0.0), PositionSetpoint((1e9, -1e9, -1e9)))
    g = pc.gains
    assert math.hypot(*out.velocity_sp_ned_mps[:2]) <= g.vel_max_xy_mps + 1e-9
    assert out.velocity_sp_ned_mps[2] >= -g.vel_max_up_mps
    assert out.thrust_n <= g.thrust_max_frac * CFG.max_thrust_n
    tilt = math.acos(quat_dcm_z(out.quat_frd_to_ned)[2])
    assert tilt <= g.tilt_max_rad + 1e-9
    fc = FlightController(CFG)
    out = fc.rate_control(0.004, Plant(CFG).state(), (0.0, 0.0, 0.0), math.nan)
    assert out.thrust_n == 0.0


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_realistic_mission_takeoff_waypoints_land(seed: int) -> None:
    """Lag, drag, gusts and noise: take off, visit waypoints, land; never NaN, never underground."""
    cfg = VehicleConfig.profile("realistic")
    p = Plant(cfg, seed=seed)
    p.reset((0.0, 0.0, 0.0), 0.0)
    fc = FlightController(cfg)
    trace: list = []
    for wp, yaw in (((0.0, 0.0, -2.0), 0.0), ((3.0, 0.0, -3.0), 1.0), ((3.0, -3.0, -2.0), -2.0)):
        _fly(p, fc, PositionSetpoint(wp, yaw_rad=yaw), 12.0, trace)
        assert math.dist(p.position_ned_m, wp) < 0.25
        assert abs(math.remainder(p.euler_rad[2] - yaw, 2 * math.pi)) < 0.05
    _fly(p, fc, PositionSetpoint((3.0, -3.0, 0.0), (0.0, 0.0, 0.7), yaw_rad=-2.0, control_z_position=False),
         10.0, trace)
    assert p.on_ground
    assert all(s.is_finite() and s.position_ned_m[2] <= 0.0 for s in trace)
    assert p.nonfinite_commands == 0 and p.nonfinite_state_resets == 0 and p.rate_clamps == 0
