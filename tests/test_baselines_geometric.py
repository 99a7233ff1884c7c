"""Geometric SE(3) controller (Lee et al. 2010) in NED/FRD: signs, feed-forward, poles, guards."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from support.closed_loop import closed_loop_jacobian, euler_from_matrix, mat

from ucfas_mav.control.geometric import (
    AttitudeSingularityError,
    GeometricController,
    GeometricGains,
    commanded_attitude,
    rotation_from_euler_zyx,
)
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.types import Limit, ReferenceSample, VehicleState

PARAMS = VehicleParams.paper()


def _vee(s: np.ndarray) -> np.ndarray:
    return np.array([s[2, 1] - s[1, 2], s[0, 2] - s[2, 0], s[1, 0] - s[0, 1]]) * 0.5


def _hover_state(pos=(0.0, 0.0, -1.5), euler=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0)):
    return VehicleState(0.0, pos, vel, euler, rates)


# --- signs ---------------------------------------------------------------------------


def test_hover_on_reference_gives_weight_and_zero_torque() -> None:
    ctl = GeometricController(PARAMS)
    out = ctl.compute(
        _hover_state(euler=(0.0, 0.0, 0.4)), ReferenceSample(0.0, (0.0, 0.0, -1.5), yaw_rad=0.4)
    )
    assert out.limits == Limit.NONE
    assert out.command.thrust_n == pytest.approx(PARAMS.weight_n, rel=1e-12)
    assert max(abs(t) for t in out.command.torque_frd_nm) < 1e-12


def test_signs_of_position_and_yaw_errors() -> None:
    ctl = GeometricController(PARAMS)
    ref = ReferenceSample(0.0, (0.0, 0.0, -1.5))
    # Below the reference (z down larger): more thrust than the weight.
    assert ctl.compute(_hover_state(pos=(0.0, 0.0, -1.0)), ref).command.thrust_n > PARAMS.weight_n
    # Above: less.
    assert ctl.compute(_hover_state(pos=(0.0, 0.0, -2.0)), ref).command.thrust_n < PARAMS.weight_n
    # North of the reference: must accelerate south = pitch nose up = positive pitch torque (FRD y).
    tq = ctl.compute(_hover_state(pos=(0.5, 0.0, -1.5)), ref).command.torque_frd_nm
    assert tq[1] > 0.0 and abs(tq[0]) < 1e-9
    # East of the reference: must accelerate west = roll left = negative roll torque (FRD x).
    tq = ctl.compute(_hover_state(pos=(0.0, 0.5, -1.5)), ref).command.torque_frd_nm
    assert tq[0] < 0.0 and abs(tq[1]) < 1e-9
    # Yaw short of the reference: positive yaw torque (FRD z, clockwise seen from above).
    tq = ctl.compute(
        _hover_state(), ReferenceSample(0.0, (0.0, 0.0, -1.5), yaw_rad=0.3)
    ).command.torque_frd_nm
    assert tq[2] > 0.0


def test_commanded_yaw_is_reference_yaw_exactly() -> None:
    rng = random.Random(3)
    for _ in range(50):
        force = (rng.uniform(-3, 3), rng.uniform(-3, 3), -rng.uniform(2, 10))
        yaw = rng.uniform(-3.0, 3.0)
        cmd = commanded_attitude(force, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), yaw, 0.0, 0.0)
        r = mat(cmd.rotation)
        assert np.allclose(r.T @ r, np.eye(3), atol=1e-12) and np.linalg.det(r) == pytest.approx(1.0)
        assert euler_from_matrix(r)[2] == pytest.approx(yaw, abs=1e-12)
        assert np.allclose(r[:, 2], -np.asarray(force) / np.linalg.norm(force), atol=1e-12)


def test_rotation_from_euler_matches_frames_quaternion() -> None:
    from ucfas_mav.core.frames import euler_zyx_to_quat, quat_rotate

    e = (0.3, -0.2, 1.1)
    q = euler_zyx_to_quat(*e)
    cols = rotation_from_euler_zyx(e)
    for i, col in enumerate(cols):
        basis = [0.0, 0.0, 0.0]
        basis[i] = 1.0
        assert np.allclose(col, quat_rotate(q, tuple(basis)), atol=1e-14)


# --- feed-forward closed forms against finite differences ------------------------------


def _force_signal(t: float):
    """A smooth desired force A(t) [N] and its two derivatives (NED, mostly upward)."""
    a = np.array([1.2 * math.sin(1.3 * t), -0.8 * math.cos(0.7 * t), -6.0 + 1.5 * math.sin(0.9 * t)])
    ad = np.array(
        [1.2 * 1.3 * math.cos(1.3 * t), 0.8 * 0.7 * math.sin(0.7 * t), 1.5 * 0.9 * math.cos(0.9 * t)]
    )
    add = np.array(
        [-1.2 * 1.69 * math.sin(1.3 * t), 0.8 * 0.49 * math.cos(0.7 * t), -1.5 * 0.81 * math.sin(0.9 * t)]
    )
    yaw = 0.7 * math.sin(0.5 * t) + 0.2 * t
    yaw_d = 0.35 * math.cos(0.5 * t) + 0.2
    yaw_dd = -0.175 * math.sin(0.5 * t)
    return tuple(a), tuple(ad), tuple(add), yaw, yaw_d, yaw_dd


@pytest.mark.parametrize("t", [0.0, 0.7, 2.3, 5.1])
def test_commanded_rates_match_finite_differences_of_rotation(t: float) -> None:
    h = 1e-5

    def at(tt: float):
        return commanded_attitude(*_force_signal(tt))

    c0, cp, cm = at(t), at(t + h), at(t - h)
    r0, rp, rm = mat(c0.rotation), mat(cp.rotation), mat(cm.rotation)
    rdot_fd = (rp - rm) / (2 * h)
    rddot_fd = (rp - 2 * r0 + rm) / (h * h)
    assert np.allclose(mat(c0.rotation_dot), rdot_fd, atol=1e-8)
    assert np.allclose(mat(c0.rotation_ddot), rddot_fd, atol=1e-4)
    omega_fd = _vee(r0.T @ rdot_fd)
    assert np.allclose(c0.rates_frd_radps, omega_fd, atol=1e-8)
    omegadot_fd = (np.asarray(cp.rates_frd_radps) - np.asarray(cm.rates_frd_radps)) / (2 * h)
    assert np.allclose(c0.rates_dot_frd_radps2, omegadot_fd, atol=1e-7)
    # R' = R W^ exactly (not only its antisymmetric part).
    w = np.asarray(c0.rates_frd_radps)
    what = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    assert np.allclose(mat(c0.rotation_dot), r0 @ what, atol=1e-12)


def test_commanded_attitude_singularities_raise() -> None:
    with pytest.raises(AttitudeSingularityError):
        commanded_attitude((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0)
    # Thrust axis along the heading's y axis (yaw 0: y_c = east).
    with pytest.raises(AttitudeSingularityError):
        commanded_attitude((0.0, -5.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, 0.0, 0.0)


def test_closed_loop_commanded_rates_are_derivatives_of_commanded_attitude() -> None:
    """Along the flown closed loop (with tracking errors), W_c and W_c' are d/dt of R_c."""
    from ucfas_mav.core.rigid_body import RigidBody, RigidBodyState

    ctl = GeometricController(PARAMS)
    w_, r_ = 0.8, 1.0

    def ref(t: float) -> ReferenceSample:
        c, s = math.cos(w_ * t), math.sin(w_ * t)
        return ReferenceSample(
            t,
            (r_ * c, r_ * s, -1.5),
            (-r_ * w_ * s, r_ * w_ * c, 0.0),
            (-r_ * w_**2 * c, -r_ * w_**2 * s, 0.0),
            (r_ * w_**3 * s, -r_ * w_**3 * c, 0.0),
            (r_ * w_**4 * c, r_ * w_**4 * s, 0.0),
            yaw_rad=0.5 * t,
            yaw_rate_radps=0.5,
        )

    rb = RigidBody(
        PARAMS.mass_kg,
        PARAMS.inertia_kgm2,
        PARAMS.gravity_mps2,
        RigidBodyState((0.4, -0.3, -1.0), (0.2, 0.0, 0.1), (1.0, 0.0, 0.0, 0.0), (0.1, -0.2, 0.05)),
    )
    dt = 1.0 / 4000.0
    rot, rates, rates_dot = [], [], []
    for k in range(600):
        st = rb.state
        vs = st.vehicle_state(k * dt)
        out = ctl.compute(vs, ref(k * dt))
        assert out.limits == Limit.NONE
        d = out.diagnostics
        rot.append(mat(d.commanded_rotation))
        rates.append(np.asarray(d.commanded_rates_frd_radps))
        rates_dot.append(np.asarray(d.commanded_rates_dot_frd_radps2))
        rb.step(dt, out.command.thrust_n, out.command.torque_frd_nm)
    for k in (100, 300, 500):
        omega_fd = _vee(rot[k].T @ (rot[k + 1] - rot[k - 1]) / (2 * dt))
        assert np.linalg.norm(omega_fd - rates[k]) < 2e-3 * max(1.0, np.linalg.norm(rates[k]))
        wdot_fd = (rates[k + 1] - rates[k - 1]) / (2 * dt)
        assert np.linalg.norm(wdot_fd - rates_dot[k]) < 2e-2 * max(1.0, np.linalg.norm(rates_dot[k]))
    # The errors were not trivially zero: the check saw a real transient.
    assert np.linalg.norm(rates[100]) > 0.1


# --- gains and the linearised closed-loop poles --------------------------------------------


def test_matched_gains_place_uc_fas_poles_on_the_linearised_closed_loop() -> None:
    ctl = GeometricController(PARAMS)
    jac = closed_loop_jacobian(ctl, ReferenceSample(0.0, (0.3, -0.2, -1.5), yaw_rad=0.6), PARAMS)
    poles = np.sort_complex(np.linalg.eigvals(jac))
    # UC-FAS: X and Y {-5,-6,-7,-8} each, z {-4,-5}, yaw {-4,-5}.
    expected = np.sort_complex(np.array([-5, -6, -7, -8] * 2 + [-4, -5] * 2, dtype=complex))
    print("geometric linearised closed-loop poles:", np.round(poles.real, 6))
    assert np.allclose(poles, expected, atol=1e-4)
    eig = ctl.gains.eigenvalues(PARAMS)
    assert sorted(z.real for z in eig["north"] + eig["pitch"]) == pytest.approx([-8, -7, -6, -5])
    assert sorted(z.real for z in eig["down"]) == pytest.approx([-5, -4])


def test_gains_from_poles_validation_and_round_trip() -> None:
    g = GeometricGains.from_poles(PARAMS, xy=(-2.0, -3.0))
    assert g.position_npm[0] == pytest.approx(6.0 * PARAMS.mass_kg)
    assert g.velocity_nspm[0] == pytest.approx(5.0 * PARAMS.mass_kg)
    assert GeometricGains.from_dict(g.to_dict()) == g
    with pytest.raises(ValueError):
        GeometricGains.from_poles(PARAMS, z=(1.0, -2.0))
    with pytest.raises(ValueError):
        GeometricGains((1.0, 1.0, float("nan")), (1, 1, 1), (1, 1, 1), (1, 1, 1))
    ctl = GeometricController(PARAMS, g)
    again = GeometricController.from_config(ctl.to_config())
    assert again.gains == g and again.params == PARAMS


# --- saturation and guards ---------------------------------------------------------------


def test_saturation_clamps_and_flags() -> None:
    params = PARAMS.with_(thrust_min_n=0.0, thrust_max_n=8.0, torque_max_nm=(0.05, 0.05, 0.02))
    ctl = GeometricController(params)
    out = ctl.compute(_hover_state(pos=(3.0, -3.0, 2.0)), ReferenceSample(0.0, (0.0, 0.0, -1.5), yaw_rad=2.0))
    c = out.command
    assert c.thrust_n == 8.0 and out.limits & Limit.THRUST_HIGH
    assert all(abs(t) <= m for t, m in zip(c.torque_frd_nm, params.torque_max_nm))
    assert out.limits & Limit.TORQUE_Z
    assert out.diagnostics.thrust_unsat_n > 8.0
    # Above the reference and falling is fine; far above commands the thrust floor.
    out = ctl.compute(_hover_state(pos=(0.0, 0.0, -30.0)), ReferenceSample(0.0, (0.0, 0.0, -1.5)))
    assert out.command.thrust_n == 0.0 and out.limits & Limit.THRUST_LOW


def test_non_finite_input_gives_bounded_fallback_with_guard_flag() -> None:
    ctl = GeometricController(PARAMS)
    nan, inf = float("nan"), float("inf")
    ref = ReferenceSample(0.0, (0.0, 0.0, -1.5))
    for st in (
        _hover_state(pos=(nan, 0.0, -1.0)),
        _hover_state(rates=(inf, 0.0, 0.0)),
        VehicleState(nan, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    ):
        out = ctl.compute(st, ref)
        assert out.limits & Limit.GUARD_NONFINITE
        assert all(math.isfinite(v) for v in (out.command.thrust_n, *out.command.torque_frd_nm))
    out = ctl.compute(_hover_state(), ReferenceSample(0.0, (0.0, 0.0, -1.5), snap_ned_mps4=(nan, 0.0, 0.0)))
    assert out.limits & Limit.GUARD_NONFINITE and out.command.thrust_n == pytest.approx(PARAMS.weight_n)


def test_singular_commanded_attitude_falls_back_with_guard() -> None:
    ctl = GeometricController(PARAMS)
    # Reference acceleration = gravity exactly and no error: A = 0, free fall commanded.
    out = ctl.compute(
        _hover_state(), ReferenceSample(0.0, (0.0, 0.0, -1.5), acceleration_ned_mps2=(0.0, 0.0, 9.8))
    )
    assert out.limits & Limit.GUARD_U0
    assert all(math.isfinite(v) for v in (out.command.thrust_n, *out.command.torque_frd_nm))


def test_random_and_extreme_inputs_never_give_non_finite_or_unbounded_commands() -> None:
    params = PARAMS.with_(thrust_min_n=0.0, thrust_max_n=15.0)
    ctl = GeometricController(params)
    rng = random.Random(11)

    def v(scale: float):
        return tuple(rng.choice([rng.uniform(-scale, scale), 1e300, -1e300, 0.0]) for _ in range(3))

    for _ in range(2000):
        st = VehicleState(
            0.0, v(100), v(50), (rng.uniform(-4, 4), rng.uniform(-1.6, 1.6), rng.uniform(-9, 9)), v(30)
        )
        ref = ReferenceSample(
            0.0, v(100), v(20), v(20), v(50), v(100), rng.uniform(-50, 50), rng.uniform(-5, 5)
        )
        c = ctl.compute(st, ref).command
        assert math.isfinite(c.thrust_n) and params.thrust_min_n <= c.thrust_n <= params.thrust_max_n
        assert all(math.isfinite(t) and abs(t) <= m for t, m in zip(c.torque_frd_nm, params.torque_max_nm))


def test_control_law_matches_a_matrix_transcription_of_lee_et_al() -> None:
    """Thrust and moment against Lee et al. (2010) eqs. written with numpy matrices, random states."""
    params = PARAMS.with_(thrust_min_n=-1e6, thrust_max_n=1e6, torque_max_nm=(1e6, 1e6, 1e6))
    ctl = GeometricController(params)
    k = ctl.gains
    m, g = params.mass_kg, params.gravity_mps2
    jm = np.diag(params.inertia_kgm2)
    e3 = np.array([0.0, 0.0, 1.0])
    kx, kv, kr, kw = (
        np.diag(getattr(k, n)) for n in ("position_npm", "velocity_nspm", "attitude_nmprad", "rate_nmsprad")
    )

    def hat(w: np.ndarray) -> np.ndarray:
        return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])

    rng = np.random.default_rng(4)
    for _ in range(200):
        st = VehicleState(
            0.0,
            tuple(rng.normal(0, 1, 3)),
            tuple(rng.normal(0, 1, 3)),
            (rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), rng.uniform(-3, 3)),
            tuple(rng.normal(0, 1, 3)),
        )
        ref = ReferenceSample(
            0.0,
            tuple(rng.normal(0, 1, 3)),
            tuple(rng.normal(0, 1, 3)),
            tuple(rng.normal(0, 1, 3)),
            tuple(rng.normal(0, 1, 3)),
            tuple(rng.normal(0, 1, 3)),
            rng.uniform(-3, 3),
            rng.normal(),
            rng.normal(),
        )
        out = ctl.compute(st, ref)
        assert out.limits == Limit.NONE
        r = mat(rotation_from_euler_zyx(st.euler_rad))
        om = np.asarray(st.rates_frd_radps)
        ex = np.subtract(st.position_ned_m, ref.position_ned_m)
        ev = np.subtract(st.velocity_ned_mps, ref.velocity_ned_mps)
        a = -kx @ ex - kv @ ev - m * g * e3 + m * np.asarray(ref.acceleration_ned_mps2)
        f = -a @ r @ e3
        acc = g * e3 - f * r @ e3 / m
        ea = acc - np.asarray(ref.acceleration_ned_mps2)
        a_dot = -kx @ ev - kv @ ea + m * np.asarray(ref.jerk_ned_mps3)
        f_dot = -(a_dot @ r @ e3 + a @ r @ hat(om) @ e3)
        ej = -(f_dot * r @ e3 + f * r @ hat(om) @ e3) / m - np.asarray(ref.jerk_ned_mps3)
        a_ddot = -kx @ ea - kv @ ej + m * np.asarray(ref.snap_ned_mps4)
        c = commanded_attitude(
            tuple(a), tuple(a_dot), tuple(a_ddot), ref.yaw_rad, ref.yaw_rate_radps, ref.yaw_accel_radps2
        )
        rc, wc, wcd = mat(c.rotation), np.asarray(c.rates_frd_radps), np.asarray(c.rates_dot_frd_radps2)
        e_r = 0.5 * _vee(rc.T @ r - r.T @ rc)  # Lee: e_R = (R_c^T R - R^T R_c)^v / 2
        e_w = om - r.T @ rc @ wc
        moment = (
            -kr @ e_r - kw @ e_w + np.cross(om, jm @ om) - jm @ (hat(om) @ r.T @ rc @ wc - r.T @ rc @ wcd)
        )
        assert out.command.thrust_n == pytest.approx(f, rel=1e-12, abs=1e-12)
        assert np.allclose(out.command.torque_frd_nm, moment, rtol=1e-10, atol=1e-12)
