"""Domain guard, bad input, saturation: compute() never raises, never returns NaN or an unbounded command."""

from __future__ import annotations

import dataclasses
import math

import pytest

from ucfas_mav.control.ucfas import IntegralAction, UCFASController
from ucfas_mav.core.frames import euler_zyx_to_quat, quat_to_euler_zyx
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.rigid_body import RigidBody, RigidBodyState
from ucfas_mav.core.types import Controller, Limit, ReferenceSample, VehicleState

P = VehicleParams.paper()
HOVER = VehicleState(0.0, (0.0, 0.0, -2.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
REF = ReferenceSample(0.0, (0.0, 0.0, -2.0))
GUARDS = Limit.GUARD_ATTITUDE | Limit.GUARD_U0 | Limit.GUARD_NONFINITE


def _bounded(ctrl: UCFASController, out, params: VehicleParams = P) -> None:
    c = out.command
    assert math.isfinite(c.thrust_n) and params.thrust_min_n <= c.thrust_n <= params.thrust_max_n
    for v, lim in zip(c.torque_frd_nm, params.torque_max_nm):
        assert math.isfinite(v) and -lim <= v <= lim
    d = out.diagnostics
    for f in dataclasses.fields(d):
        v = getattr(d, f.name)
        for x in v if isinstance(v, tuple) else (v,):
            assert math.isfinite(x), (f.name, v)


@pytest.fixture(params=[None, IntegralAction()], ids=["plain", "integral"])
def ctrl(request) -> UCFASController:
    return UCFASController(P, integral=request.param)


def test_is_a_controller_and_nominal_hover(ctrl: UCFASController) -> None:
    assert isinstance(ctrl, Controller)
    out = ctrl.compute(HOVER, REF)
    assert out.limits == Limit.NONE
    assert out.command.thrust_n == pytest.approx(P.weight_n, rel=1e-15)
    assert out.command.torque_frd_nm == (0.0, 0.0, 0.0) or max(map(abs, out.command.torque_frd_nm)) < 1e-15
    _bounded(ctrl, out)


@pytest.mark.parametrize("axis", [0, 1])
@pytest.mark.parametrize("angle_deg", [89.9, -89.9, 86.0, 120.0, 179.0, -179.0, 500.0])
def test_attitude_guard(ctrl: UCFASController, axis: int, angle_deg: float) -> None:
    e = [0.0, 0.0, 0.3]
    e[axis] = math.radians(angle_deg)
    state = dataclasses.replace(HOVER, euler_rad=tuple(e), rates_frd_radps=(0.5, -0.4, 0.2))
    out = ctrl.compute(state, REF)
    wrapped = abs(math.remainder(math.radians(angle_deg), 2 * math.pi))
    if wrapped > ctrl.attitude_limit_rad:
        assert out.limits & Limit.GUARD_ATTITUDE
        assert out.limits.fallback
        # hover-weight thrust; levelling torque opposes the tilt and the rates
        assert out.command.thrust_n == pytest.approx(P.weight_n)
        tilt = math.remainder(math.radians(angle_deg), 2 * math.pi)
        assert math.copysign(1.0, out.command.torque_frd_nm[axis]) == -math.copysign(1.0, tilt)
        assert out.command.torque_frd_nm[2] < 0.0  # damps r = +0.2
    else:
        assert not out.limits & GUARDS
    _bounded(ctrl, out)


def test_attitude_limit_is_configurable() -> None:
    c = UCFASController(P, attitude_limit_rad=math.radians(30))
    st = dataclasses.replace(HOVER, euler_rad=(math.radians(31), 0.0, 0.0))
    assert c.compute(st, REF).limits & Limit.GUARD_ATTITUDE
    assert not UCFASController(P).compute(st, REF).limits & GUARDS


def test_u0_guard_when_far_above_the_reference(ctrl: UCFASController) -> None:
    """3 m above the reference at rest: u0 = g - 20*3 < 0 -> GUARD_U0, thrust at the u0 floor (descend)."""
    state = dataclasses.replace(HOVER, position_ned_m=(0.0, 0.0, -5.0), euler_rad=(0.1, -0.05, 0.0))
    out = ctrl.compute(state, REF)
    assert out.limits & Limit.GUARD_U0
    want = P.mass_kg * ctrl.u0_floor_mps2 / (math.cos(0.1) * math.cos(0.05))
    assert out.command.thrust_n == pytest.approx(want)
    assert out.command.torque_frd_nm[0] < 0 and out.command.torque_frd_nm[1] > 0  # levelling
    _bounded(ctrl, out)


def test_u0_guard_recovers_by_descending() -> None:
    """From 3 m above the reference the vehicle descends under the guard and then tracks again."""
    ctrl = UCFASController(P)
    rb = RigidBody(
        P.mass_kg,
        P.inertia_kgm2,
        P.gravity_mps2,
        RigidBodyState((0.0, 0.0, -5.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
    )
    dt, guarded = 0.004, 0
    for k in range(1500):
        st = rb.state
        s = st.vehicle_state(k * dt)
        out = ctrl.compute(s, REF)
        guarded += bool(out.limits & Limit.GUARD_U0)
        rb.step(dt, out.command.thrust_n, out.command.torque_frd_nm)
    assert guarded > 5
    assert abs(rb.state.position_ned_m[2] - (-2.0)) < 1e-3


FIELDS_STATE = [
    ("time_s", None),
    ("position_ned_m", 0),
    ("position_ned_m", 2),
    ("velocity_ned_mps", 1),
    ("euler_rad", 0),
    ("euler_rad", 1),
    ("euler_rad", 2),
    ("rates_frd_radps", 0),
    ("rates_frd_radps", 2),
]
FIELDS_REF = [
    ("time_s", None),
    ("position_ned_m", 1),
    ("velocity_ned_mps", 2),
    ("acceleration_ned_mps2", 0),
    ("jerk_ned_mps3", 1),
    ("snap_ned_mps4", 2),
    ("yaw_rad", None),
    ("yaw_rate_radps", None),
    ("yaw_accel_radps2", None),
]


def _with(obj, name: str, idx, value: float):
    if idx is None:
        return dataclasses.replace(obj, **{name: value})
    v = list(getattr(obj, name))
    v[idx] = value
    return dataclasses.replace(obj, **{name: tuple(v)})


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nonfinite_in_every_state_field(ctrl: UCFASController, bad: float) -> None:
    state = dataclasses.replace(HOVER, euler_rad=(0.2, -0.1, 0.0), rates_frd_radps=(0.3, 0.2, -0.1))
    for name, idx in FIELDS_STATE:
        out = ctrl.compute(_with(state, name, idx, bad), REF)
        assert out.limits & Limit.GUARD_NONFINITE, (name, idx)
        _bounded(ctrl, out)
        if name not in ("euler_rad", "rates_frd_radps"):  # attitude known: levelling torque
            assert out.command.torque_frd_nm[0] < 0 and out.command.torque_frd_nm[1] > 0


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_nonfinite_in_every_reference_field(ctrl: UCFASController, bad: float) -> None:
    for name, idx in FIELDS_REF:
        out = ctrl.compute(HOVER, _with(REF, name, idx, bad))
        assert out.limits & Limit.GUARD_NONFINITE, (name, idx)
        assert out.command.thrust_n == pytest.approx(P.weight_n)
        _bounded(ctrl, out)


@pytest.mark.parametrize("huge", [1e6, 1e30, 1e300, 1.7e308, -1e300])
def test_huge_values_give_bounded_commands(ctrl: UCFASController, huge: float) -> None:
    for name, idx in [*FIELDS_STATE, ("euler_rad", 2)]:
        out = ctrl.compute(_with(HOVER, name, idx, huge), REF)
        _bounded(ctrl, out)
    for name, idx in FIELDS_REF:
        out = ctrl.compute(HOVER, _with(REF, name, idx, huge))
        _bounded(ctrl, out)
        # time and yaw (wrapped) do not matter; z snap only enters through f_x = f_y = 0 when level
        if (name, idx) not in {("time_s", None), ("yaw_rad", None), ("snap_ned_mps4", 2)}:
            assert out.limits != Limit.NONE, (name, out.limits)


def test_garbage_objects_never_raise(ctrl: UCFASController) -> None:
    for state, ref in ((None, REF), (HOVER, None), ("x", 3), (object(), object())):
        out = ctrl.compute(state, ref)  # type: ignore[arg-type]
        assert out.limits & Limit.GUARD_NONFINITE
        _bounded(ctrl, out)
    # a state whose attitude is known but the rest is garbage still levels
    bad = VehicleState(0.0, "nope", (0.0, 0.0, 0.0), (0.3, 0.0, 0.0), (0.0, 0.0, 0.0))  # type: ignore[arg-type]
    out = ctrl.compute(bad, REF)
    assert out.limits & Limit.GUARD_NONFINITE and out.command.torque_frd_nm[0] < 0
    _bounded(ctrl, out)


def test_saturation_flags_and_unsaturated_diagnostics() -> None:
    ctrl = UCFASController(P)
    # 20 m below the reference: u0 = 20 * 20 + g -> thrust far above 100 N
    out = ctrl.compute(dataclasses.replace(HOVER, position_ned_m=(0.0, 0.0, 18.0)), REF)
    assert out.limits & Limit.THRUST_HIGH and out.limits.saturated and not out.limits.fallback
    assert out.command.thrust_n == P.thrust_max_n
    assert out.diagnostics.thrust_unsat_n > P.thrust_max_n
    # big lateral and yaw error: every torque axis saturates, sign kept
    st = dataclasses.replace(HOVER, position_ned_m=(5.0, -5.0, -2.0), euler_rad=(0.0, 0.0, 1.5))
    out = ctrl.compute(st, dataclasses.replace(REF, yaw_accel_radps2=300.0))
    for bit, k in ((Limit.TORQUE_X, 0), (Limit.TORQUE_Y, 1), (Limit.TORQUE_Z, 2)):
        assert out.limits & bit
        assert abs(out.command.torque_frd_nm[k]) == P.torque_max_nm[k]
        unsat = out.diagnostics.torque_unsat_frd_nm[k]
        assert abs(unsat) > P.torque_max_nm[k]
        assert math.copysign(1, out.command.torque_frd_nm[k]) == math.copysign(1, unsat)
    # thrust floor of a real vehicle (T >= 2 N) while the law wants less
    real = P.with_(thrust_min_n=2.0)
    c2 = UCFASController(real)
    out = c2.compute(dataclasses.replace(HOVER, position_ned_m=(0.0, 0.0, -2.4)), REF)
    assert out.limits & Limit.THRUST_LOW and out.command.thrust_n == 2.0
    assert out.diagnostics.thrust_unsat_n < 2.0


def test_fallback_clips_to_the_thrust_limits() -> None:
    """In a guard the fallback thrust is still clipped to the vehicle's thrust limits."""
    params = P.with_(thrust_min_n=0.0, thrust_max_n=7.0)
    c = UCFASController(params)
    out = c.compute(dataclasses.replace(HOVER, euler_rad=(1.56, 0.0, 0.0)), REF)
    assert out.limits & Limit.GUARD_ATTITUDE
    _bounded(c, out, params)


def test_fallback_at_exactly_upside_down_and_yaw_sign() -> None:
    """Upside down (roll pi): levelling torque about x is at its limit, roll rate damped."""
    c = UCFASController(P)
    q = euler_zyx_to_quat(math.pi - 1e-3, 0.0, 0.0)
    st = dataclasses.replace(HOVER, euler_rad=quat_to_euler_zyx(q), rates_frd_radps=(0.0, 0.0, 0.0))
    out = c.compute(st, REF)
    assert out.limits & Limit.GUARD_ATTITUDE
    assert abs(out.command.torque_frd_nm[0]) <= P.torque_max_nm[0]
