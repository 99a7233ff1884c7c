"""Boundary frames: NED/FRD in, FRD torque out, every sign checked physically and by symmetry."""

from __future__ import annotations

import dataclasses
import math
import random

import pytest

from ucfas_mav.control.ucfas import UCFASController
from ucfas_mav.core.frames import euler_zyx_to_quat, quat_to_euler_zyx
from ucfas_mav.core.params import VehicleParams
from ucfas_mav.core.rigid_body import RigidBody, RigidBodyState
from ucfas_mav.core.types import Limit, ReferenceSample, VehicleState

P = VehicleParams.paper()
HOVER = VehicleState(0.0, (0.0, 0.0, -2.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
REF = ReferenceSample(0.0, (0.0, 0.0, -2.0))


def _fly(ctrl: UCFASController, state: VehicleState, ref: ReferenceSample, seconds: float, dt: float = 0.002):
    rb = RigidBody(
        P.mass_kg,
        P.inertia_kgm2,
        P.gravity_mps2,
        RigidBodyState(
            state.position_ned_m,
            state.velocity_ned_mps,
            euler_zyx_to_quat(*state.euler_rad),
            state.rates_frd_radps,
        ),
    )
    for k in range(round(seconds / dt)):
        st = rb.state
        s = st.vehicle_state(k * dt)
        out = ctrl.compute(s, dataclasses.replace(ref, time_s=k * dt))
        rb.step(dt, out.command.thrust_n, out.command.torque_frd_nm)
    return rb.state


def test_yaw_error_in_ned_gives_negative_frd_z_torque_and_turns_back() -> None:
    """Yaw +0.1 rad (nose turned east of the reference, NED yaw is clockwise seen from above):
    the vehicle must turn back (negative yaw acceleration about the down axis), i.e. a
    negative FRD z torque; simulated for 50 ms the yaw decreases."""
    ctrl = UCFASController(P)
    st = dataclasses.replace(HOVER, euler_rad=(0.0, 0.0, 0.1))
    out = ctrl.compute(st, REF)
    assert out.limits == Limit.NONE
    assert out.command.torque_frd_nm[2] < 0.0
    assert abs(out.command.torque_frd_nm[0]) < 1e-12 and abs(out.command.torque_frd_nm[1]) < 1e-12
    end = _fly(ctrl, st, REF, 0.05)
    yaw = quat_to_euler_zyx(end.quat_frd_to_ned)[2]
    assert yaw < 0.1 - 1e-4 and end.rates_frd_radps[2] < 0.0
    # and it converges to the reference yaw
    end = _fly(ctrl, st, REF, 3.0)
    assert abs(quat_to_euler_zyx(end.quat_frd_to_ned)[2]) < 1e-4


def test_yaw_rate_reference_sign() -> None:
    ctrl = UCFASController(P)
    out = ctrl.compute(HOVER, dataclasses.replace(REF, yaw_rate_radps=0.5))
    assert out.command.torque_frd_nm[2] > 0.0  # spin up clockwise seen from above = +r about FRD z (down)


@pytest.mark.parametrize(
    ("offset_ned", "axis", "sign"),
    [
        ((0.5, 0.0, 0.0), 1, +1),  # north of the reference: pitch nose up (tilt thrust south): +tau_y
        ((-0.5, 0.0, 0.0), 1, -1),
        ((0.0, 0.5, 0.0), 0, -1),  # east of it: roll left (tilt thrust west): -tau_x
        ((0.0, -0.5, 0.0), 0, +1),
    ],
)
def test_position_error_torque_signs_and_motion(offset_ned, axis: int, sign: int) -> None:
    ctrl = UCFASController(P)
    pos = tuple(a + b for a, b in zip(HOVER.position_ned_m, offset_ned))
    st = dataclasses.replace(HOVER, position_ned_m=pos)
    out = ctrl.compute(st, REF)
    assert out.limits == Limit.NONE
    assert math.copysign(1.0, out.command.torque_frd_nm[axis]) == sign
    assert abs(out.command.torque_frd_nm[1 - axis]) < 1e-12
    end = _fly(ctrl, st, REF, 0.3)
    k = 0 if offset_ned[0] else 1
    # moving back towards the reference
    assert end.velocity_ned_mps[k] * offset_ned[k] < 0.0
    end = _fly(ctrl, st, REF, 4.0)
    assert max(abs(a - b) for a, b in zip(end.position_ned_m, REF.position_ned_m)) < 1e-4


def test_altitude_sign() -> None:
    ctrl = UCFASController(P)
    below = ctrl.compute(
        dataclasses.replace(HOVER, position_ned_m=(0.0, 0.0, -1.9)), REF
    )  # 0.1 m low (NED z down)
    above = ctrl.compute(dataclasses.replace(HOVER, position_ned_m=(0.0, 0.0, -2.1)), REF)
    assert below.command.thrust_n > P.weight_n > above.command.thrust_n
    assert below.command.thrust_n == pytest.approx(P.mass_kg * (P.gravity_mps2 + 20 * 0.1))
    climbing_ref = dataclasses.replace(REF, velocity_ned_mps=(0.0, 0.0, -1.0))  # reference climbs
    assert ctrl.compute(HOVER, climbing_ref).command.thrust_n > P.weight_n


def _random_case(rng: random.Random) -> tuple[VehicleState, ReferenceSample]:
    def v(a: float) -> tuple[float, float, float]:
        return (rng.uniform(-a, a), rng.uniform(-a, a), rng.uniform(-a, a))

    st = VehicleState(
        rng.uniform(0, 10),
        v(20),
        v(1),
        (rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-3, 3)),
        v(0.5),
    )
    near = tuple(a + b for a, b in zip(st.position_ned_m, v(0.3)))
    ref = ReferenceSample(
        st.time_s, near, v(1), v(1), v(1), v(1), rng.uniform(-3, 3), rng.uniform(-1, 1), rng.uniform(-1, 1)
    )
    return st, ref


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-9 * max(1.0, abs(a), abs(b))


def test_mirror_symmetry_about_the_north_down_plane() -> None:
    """Mirroring east -> west maps (thrust, tau_x, tau_y, tau_z) to (thrust, -tau_x, tau_y, -tau_z)."""
    ctrl = UCFASController(P)
    rng = random.Random(5)
    n = 0
    for _ in range(200):
        st, ref = _random_case(rng)
        out = ctrl.compute(st, ref)
        if out.limits != Limit.NONE:
            continue
        n += 1

        def m(v):
            return (v[0], -v[1], v[2])

        st_m = VehicleState(
            st.time_s,
            m(st.position_ned_m),
            m(st.velocity_ned_mps),
            (-st.euler_rad[0], st.euler_rad[1], -st.euler_rad[2]),
            (-st.rates_frd_radps[0], st.rates_frd_radps[1], -st.rates_frd_radps[2]),
        )
        ref_m = ReferenceSample(
            ref.time_s,
            m(ref.position_ned_m),
            m(ref.velocity_ned_mps),
            m(ref.acceleration_ned_mps2),
            m(ref.jerk_ned_mps3),
            m(ref.snap_ned_mps4),
            -ref.yaw_rad,
            -ref.yaw_rate_radps,
            -ref.yaw_accel_radps2,
        )
        o2 = ctrl.compute(st_m, ref_m)
        assert _close(o2.command.thrust_n, out.command.thrust_n)
        t1, t2 = out.command.torque_frd_nm, o2.command.torque_frd_nm
        assert _close(t2[0], -t1[0]) and _close(t2[1], t1[1]) and _close(t2[2], -t1[2])
    assert n > 120


def test_invariance_to_a_rotation_about_the_vertical_and_a_shift() -> None:
    """Turning the whole scene by alpha about NED down (and shifting it) leaves the body command unchanged."""
    ctrl = UCFASController(P)
    rng = random.Random(9)
    n = 0
    for _ in range(200):
        st, ref = _random_case(rng)
        out = ctrl.compute(st, ref)
        if out.limits != Limit.NONE:
            continue
        n += 1
        a = rng.uniform(-math.pi, math.pi)
        ca, sa = math.cos(a), math.sin(a)
        shift = (rng.uniform(-50, 50), rng.uniform(-50, 50), rng.uniform(-5, 5))

        def rot(v, shift=(0.0, 0.0, 0.0), ca=ca, sa=sa):
            return (ca * v[0] - sa * v[1] + shift[0], sa * v[0] + ca * v[1] + shift[1], v[2] + shift[2])

        st_r = VehicleState(
            st.time_s,
            rot(st.position_ned_m, shift),
            rot(st.velocity_ned_mps),
            (st.euler_rad[0], st.euler_rad[1], st.euler_rad[2] + a),
            st.rates_frd_radps,
        )
        ref_r = ReferenceSample(
            ref.time_s,
            rot(ref.position_ned_m, shift),
            rot(ref.velocity_ned_mps),
            rot(ref.acceleration_ned_mps2),
            rot(ref.jerk_ned_mps3),
            rot(ref.snap_ned_mps4),
            ref.yaw_rad + a,
            ref.yaw_rate_radps,
            ref.yaw_accel_radps2,
        )
        o2 = ctrl.compute(st_r, ref_r)
        assert _close(o2.command.thrust_n, out.command.thrust_n)
        for x, y in zip(out.command.torque_frd_nm, o2.command.torque_frd_nm):
            assert abs(x - y) <= 1e-8 * max(1.0, abs(x)), (x, y)
    assert n > 120


def test_yaw_error_is_wrapped() -> None:
    """Reference yaw pi - 0.05 and vehicle yaw -pi + 0.05 are 0.1 rad apart, not 2 pi - 0.1."""
    ctrl = UCFASController(P)
    st = dataclasses.replace(HOVER, euler_rad=(0.0, 0.0, -math.pi + 0.05))
    ref = dataclasses.replace(REF, yaw_rad=math.pi - 0.05)
    out = ctrl.compute(st, ref)
    st2 = dataclasses.replace(HOVER, euler_rad=(0.0, 0.0, 0.1))
    out2 = ctrl.compute(st2, REF)
    assert out.command.torque_frd_nm[2] == pytest.approx(out2.command.torque_frd_nm[2], rel=1e-9)
    # continuous (unwrapped) reference yaw many turns away behaves the same
    ref3 = dataclasses.replace(REF, yaw_rad=-0.1 + 6 * math.pi)
    out3 = ctrl.compute(HOVER, ref3)
    assert out3.command.torque_frd_nm[2] == pytest.approx(out2.command.torque_frd_nm[2], rel=1e-9)
