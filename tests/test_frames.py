"""Frame conversions: the NED/FRD <-> model map (a rotation by pi about x), checked on rotation matrices."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ucfas_mav.core import frames

RNG = np.random.default_rng(7)


def rot_matrix(q: frames.Quat) -> np.ndarray:
    return np.column_stack([frames.quat_rotate(q, e) for e in ((1, 0, 0), (0, 1, 0), (0, 0, 1))])


def random_quat() -> frames.Quat:
    q = RNG.normal(size=4)
    q /= np.linalg.norm(q)
    return tuple(float(v) for v in q)  # type: ignore[return-value]


RX_PI = np.diag([1.0, -1.0, -1.0])


@pytest.mark.parametrize("_", range(50))
def test_euler_quaternion_round_trip(_: int) -> None:
    roll, yaw = RNG.uniform(-math.pi, math.pi, size=2)
    pitch = RNG.uniform(-1.5, 1.5)
    q = frames.euler_zyx_to_quat(roll, pitch, yaw)
    assert np.allclose(frames.quat_to_euler_zyx(q), (roll, pitch, yaw), atol=1e-12)
    # The quaternion's matrix is Rz(yaw) Ry(pitch) Rx(roll).
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    assert np.allclose(rot_matrix(q), rz @ ry @ rx, atol=1e-12)


@pytest.mark.parametrize("_", range(50))
def test_ned_frd_to_model_map_is_the_pi_rotation_about_x(_: int) -> None:
    q = random_quat()
    r_ned = rot_matrix(q)
    r_model = RX_PI @ r_ned @ RX_PI  # world and body both turned by pi about x
    euler_ned = frames.quat_to_euler_zyx(q)
    euler_model = frames.euler_ned_to_model(euler_ned)
    r_from_euler = rot_matrix(frames.euler_zyx_to_quat(*euler_model))
    assert np.allclose(r_model, r_from_euler, atol=1e-10)
    # Thrust: along FRD -z in NED equals along model-body +z in the model world.
    thrust = 3.7
    f_ned = r_ned @ np.array([0.0, 0.0, -thrust])
    assert np.allclose(frames.ned_to_model(tuple(f_ned)), r_model @ np.array([0.0, 0.0, thrust]))
    # Body rates and torques map by the same sign flips.
    w = RNG.normal(size=3)
    assert np.allclose(frames.rates_frd_to_model(tuple(w)), RX_PI @ w)
    assert frames.torque_model_to_frd(frames.torque_frd_to_model(tuple(w))) == tuple(w)


def test_enu_and_flu() -> None:
    assert frames.ned_to_enu((1.0, 2.0, 3.0)) == (2.0, 1.0, -3.0)
    for _ in range(20):
        q = random_quat()
        q_enu = frames.quat_frd_ned_to_flu_enu(q)
        v_flu = tuple(RNG.normal(size=3))
        v_frd = (v_flu[0], -v_flu[1], -v_flu[2])
        expected = frames.ned_to_enu(frames.quat_rotate(q, v_frd))
        assert np.allclose(frames.quat_rotate(q_enu, v_flu), expected, atol=1e-12)
    # A level vehicle facing north faces ENU +y: yaw +90 deg in ENU.
    _, _, yaw_enu = frames.quat_to_euler_zyx(frames.quat_frd_ned_to_flu_enu((1.0, 0.0, 0.0, 0.0)))
    assert yaw_enu == pytest.approx(math.pi / 2)


def test_wrap_pi() -> None:
    assert frames.wrap_pi(math.pi + 0.1) == pytest.approx(-math.pi + 0.1)
    assert frames.wrap_pi(-math.pi - 0.1) == pytest.approx(math.pi - 0.1)
    assert frames.wrap_pi(0.3) == pytest.approx(0.3)
    assert frames.wrap_pi(7 * math.pi) == pytest.approx(-math.pi)
