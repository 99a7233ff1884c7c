"""PX4-style cascade baseline: signs, pole placement on the linearised closed loop, limits, guards."""

from __future__ import annotations

import math
import random

import numpy as np
import pytest
from support.closed_loop import closed_loop_jacobian

from ucfas_mav.control.cascade import CascadeController, eigenvalues, gains_from_poles, matched_gains
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.rigid_body import RigidBody, RigidBodyState
from ucfas_mav.core.types import Limit, ReferenceSample, VehicleState

PARAMS = VehicleParams.paper()


def _state(t=0.0, pos=(0.0, 0.0, -1.5), vel=(0.0, 0.0, 0.0), euler=(0.0, 0.0, 0.0), rates=(0.0, 0.0, 0.0)):
    return VehicleState(t, pos, vel, euler, rates)


def test_hover_on_reference_gives_weight_and_zero_torque() -> None:
    ctl = CascadeController(PARAMS)
    out = ctl.compute(_state(euler=(0.0, 0.0, -0.7)), ReferenceSample(0.0, (0.0, 0.0, -1.5), yaw_rad=-0.7))
    assert out.limits == Limit.NONE
    assert out.command.thrust_n == pytest.approx(PARAMS.weight_n, rel=1e-12)
    assert max(abs(t) for t in out.command.torque_frd_nm) < 1e-12


def test_signs_of_position_and_yaw_errors() -> None:
    ctl = CascadeController(PARAMS)

    def fresh(state, reference):
        ctl.reset()
        return ctl.compute(state, reference)

    ref = ReferenceSample(0.0, (0.0, 0.0, -1.5))
    assert fresh(_state(pos=(0.0, 0.0, -1.0)), ref).command.thrust_n > PARAMS.weight_n
    assert fresh(_state(pos=(0.0, 0.0, -2.0)), ref).command.thrust_n < PARAMS.weight_n
    tq = fresh(_state(pos=(0.5, 0.0, -1.5)), ref).command.torque_frd_nm  # north of ref: pitch up
    assert tq[1] > 0.0 and abs(tq[0]) < 1e-12
    tq = fresh(_state(pos=(0.0, 0.5, -1.5)), ref).command.torque_frd_nm  # east of ref: roll left
    assert tq[0] < 0.0 and abs(tq[1]) < 1e-12
    tq = fresh(_state(), ReferenceSample(0.0, (0.0, 0.0, -1.5), yaw_rad=0.3)).command.torque_frd_nm
    assert tq[2] > 0.0
    # Velocity and acceleration feed-forward act even with zero position error.
    ff = fresh(_state(), ReferenceSample(0.0, (0.0, 0.0, -1.5), velocity_ned_mps=(1.0, 0.0, 0.0)))
    assert ff.diagnostics.acceleration_setpoint_ned_mps2[0] > 0.0
    ff = fresh(_state(), ReferenceSample(0.0, (0.0, 0.0, -1.5), acceleration_ned_mps2=(0.0, 0.0, -1.0)))
    assert ff.command.thrust_n == pytest.approx(PARAMS.mass_kg * (PARAMS.gravity_mps2 + 1.0))


def test_gains_realise_the_requested_characteristic_polynomials() -> None:
    g = matched_gains(PARAMS)
    eig = eigenvalues(g)
    assert np.allclose(np.sort(eig["north"].real), [-8, -7, -6, -5, -0.5], atol=1e-9)
    assert np.allclose(np.abs(eig["north"].imag), 0.0, atol=1e-6)
    assert np.allclose(np.sort(eig["east"].real), [-8, -7, -6, -5, -0.5], atol=1e-9)
    assert np.allclose(np.sort(eig["down"].real), [-5, -4, -0.5], atol=1e-9)
    assert np.allclose(np.sort(eig["yaw"].real), [-5, -4], atol=1e-12)
    assert g.rate.i == (0.0, 0.0, 0.0) and g.rate.d == (0.0, 0.0, 0.0) and g.position.vel_d_xy == 0.0
    no_i = gains_from_poles(PARAMS, integrator_pole=0.0)
    assert no_i.position.vel_i_xy == 0.0 and no_i.position.vel_i_z == 0.0
    assert np.allclose(np.sort(eigenvalues(no_i)["north"].real), [-8, -7, -6, -5])
    with pytest.raises(ValueError, match="no real"):
        gains_from_poles(PARAMS, integrator_pole=-2.0)
    with pytest.raises(ValueError):
        gains_from_poles(PARAMS, z=(-4.0, 1.0))
    ctl = CascadeController(PARAMS, g)
    again = CascadeController.from_config(ctl.to_config())
    assert again.gains == g and again.params == PARAMS


def _integrator_jacobian(ctl: CascadeController, ref: ReferenceSample) -> np.ndarray:
    """Closed-loop Jacobian at hover with the velocity integrator as three more states.

    The integrator's derivative is K_vi (v_sp - v), v_sp from the diagnostics; ``compute``
    uses the integrator as installed (it advances it only after use).
    """
    pg = ctl.gains.position
    ki = np.array([pg.vel_i_xy, pg.vel_i_xy, pg.vel_i_z])

    def set_extra(c: CascadeController, values: np.ndarray) -> None:
        c.reset()
        c.position.vel_integral_mps2 = list(values)

    def derivative(c: CascadeController, x: np.ndarray, out) -> np.ndarray:
        return ki * (np.asarray(out.diagnostics.velocity_setpoint_ned_mps) - x[3:6])

    return closed_loop_jacobian(
        ctl, ref, PARAMS, extra_states=3, set_extra=set_extra, extra_derivative=derivative
    )


def test_linearised_closed_loop_poles_match_uc_fas_design() -> None:
    ctl = CascadeController(PARAMS)
    jac = _integrator_jacobian(ctl, ReferenceSample(0.0, (0.2, 0.1, -1.5), yaw_rad=0.5))
    poles = np.sort_complex(np.linalg.eigvals(jac))
    print("cascade linearised closed-loop poles:", np.round(poles.real, 6))
    # UC-FAS's X, Y {-5..-8}, z {-4, -5}, yaw {-4, -5}, plus the velocity integrators at -0.5.
    expected = np.sort_complex(
        np.array([-8, -7, -6, -5, -0.5] * 2 + [-5, -4, -0.5] + [-5, -4], dtype=complex)
    )
    assert np.allclose(poles, expected, atol=1e-4)


def _spiral_ref(t: float) -> ReferenceSample:
    r, w = 1.0, 0.5
    c, s = math.cos(w * t), math.sin(w * t)
    return ReferenceSample(
        t,
        (r * c, r * s, -1.5 - 0.05 * t),
        (-r * w * s, r * w * c, -0.05),
        (-r * w * w * c, -r * w * w * s, 0.0),
        (r * w**3 * s, -r * w**3 * c, 0.0),
        (r * w**4 * c, r * w**4 * s, 0.0),
        yaw_rad=0.5 * math.sin(0.3 * t),
        yaw_rate_radps=0.15 * math.cos(0.3 * t),
        yaw_accel_radps2=-0.045 * math.sin(0.3 * t),
    )


def _fly(ctl, params_plant: VehicleParams, seconds: float, rate_hz: float = 250.0):
    rb = RigidBody(
        params_plant.mass_kg,
        params_plant.inertia_kgm2,
        params_plant.gravity_mps2,
        RigidBodyState((1.0, 0.0, -1.5), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    )
    dt = 1.0 / rate_hz
    errs = []
    for k in range(int(seconds * rate_hz)):
        t = k * dt
        s = rb.state
        st = s.vehicle_state(t)
        ref = _spiral_ref(t)
        out = ctl.compute(st, ref)
        rb.step(dt, out.command.thrust_n, out.command.torque_frd_nm)
        errs.append(np.subtract(s.position_ned_m, ref.position_ned_m))
    return np.asarray(errs)


def test_velocity_integrator_removes_steady_error_under_mass_mismatch() -> None:
    ctl = CascadeController(PARAMS)
    heavy = PARAMS.with_(mass_kg=PARAMS.mass_kg * 1.1)
    errs = _fly(ctl, heavy, 25.0)
    no_i = CascadeController(PARAMS, gains_from_poles(PARAMS, integrator_pole=0.0))
    errs_no_i = _fly(no_i, heavy, 25.0)
    late = slice(-250 * 5, None)
    # Without the integrator the vehicle sags (z down positive): about g dm/m / (K_v K_p).
    assert np.mean(errs_no_i[late, 2]) > 0.03
    assert abs(np.mean(errs[late, 2])) < 0.1 * np.mean(errs_no_i[late, 2])


def test_time_steps_gaps_and_time_going_backwards() -> None:
    ctl = CascadeController(PARAMS)
    ref = ReferenceSample(0.0, (0.0, 0.0, -1.5))
    below = (0.0, 0.0, -1.0)
    first = ctl.compute(_state(t=0.0, pos=below), ref).diagnostics
    assert first.dt_s == 0.004  # no previous sample: the nominal control period
    d = ctl.compute(_state(t=0.01, pos=below), ref).diagnostics
    assert d.dt_s == pytest.approx(0.01)
    assert d.velocity_integral_ned_mps2[2] < first.velocity_integral_ned_mps2[2] < 0.0  # asks to climb
    gap = ctl.compute(_state(t=5.0, pos=below), ref).diagnostics
    assert gap.dt_s == 0.004  # a 5 s gap is not integrated as one step
    back = ctl.compute(_state(t=1.0, pos=below), ref).diagnostics
    assert back.velocity_integral_ned_mps2 == first.velocity_integral_ned_mps2  # reset, one nominal step
    ctl.reset()
    assert ctl.compute(_state(t=0.0), ref).diagnostics.velocity_integral_ned_mps2 == (0.0, 0.0, 0.0)


def test_limits_tilt_velocity_rates_and_saturation_flags() -> None:
    params = PARAMS.with_(thrust_min_n=0.0, thrust_max_n=9.0, torque_max_nm=(0.02, 0.02, 0.01))
    ctl = CascadeController(params)
    out = ctl.compute(_state(pos=(50.0, -40.0, 20.0)), ReferenceSample(0.0, (0.0, 0.0, -1.5), yaw_rad=3.0))
    d = out.diagnostics
    pg = ctl.gains.position
    assert math.hypot(*d.velocity_setpoint_ned_mps[:2]) == pytest.approx(pg.vel_max_xy_mps)
    assert d.velocity_setpoint_ned_mps[2] == pytest.approx(-pg.vel_max_up_mps)
    _, x, y, _ = d.attitude_setpoint_quat
    assert 1.0 - 2.0 * (x * x + y * y) >= math.cos(pg.tilt_max_rad) - 1e-9
    assert all(abs(r) <= math.radians(220.0) + 1e-12 for r in d.rates_setpoint_frd_radps)
    assert out.limits & Limit.THRUST_HIGH and out.command.thrust_n == 9.0
    assert all(abs(t) <= m for t, m in zip(out.command.torque_frd_nm, params.torque_max_nm))
    assert out.limits & (Limit.TORQUE_X | Limit.TORQUE_Y | Limit.TORQUE_Z)


def test_non_finite_and_extreme_inputs_give_bounded_commands() -> None:
    params = PARAMS.with_(thrust_min_n=0.0, thrust_max_n=15.0)
    ctl = CascadeController(params)
    nan = float("nan")
    out = ctl.compute(_state(pos=(nan, 0.0, 0.0)), ReferenceSample(0.0, (0.0, 0.0, -1.5)))
    assert out.limits & Limit.GUARD_NONFINITE
    out = ctl.compute(_state(), ReferenceSample(0.0, (0.0, 0.0, -1.5), yaw_rate_radps=float("inf")))
    assert out.limits & Limit.GUARD_NONFINITE
    rng = random.Random(5)

    def v(scale: float):
        return tuple(rng.choice([rng.uniform(-scale, scale), 1e300, -1e300, 0.0]) for _ in range(3))

    for k in range(2000):
        st = VehicleState(
            k * 0.004, v(100), v(50), (rng.uniform(-4, 4), rng.uniform(-1.6, 1.6), rng.uniform(-9, 9)), v(30)
        )
        ref = ReferenceSample(
            0.0, v(100), v(20), v(20), v(50), v(100), rng.uniform(-50, 50), rng.uniform(-5, 5)
        )
        c = ctl.compute(st, ref).command
        assert math.isfinite(c.thrust_n) and params.thrust_min_n <= c.thrust_n <= params.thrust_max_n
        assert all(math.isfinite(t) and abs(t) <= m for t, m in zip(c.torque_frd_nm, params.torque_max_nm))
